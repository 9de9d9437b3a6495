"""Deployable controllers and models: ``workbench export`` (docs/export.md).

`cgen` fills the C templates from a model and a controller; `binding` compiles them with the
system C compiler (cffi) into this process; `verify` replays recorded inputs through both the
C and the Python runtime; `c_export` writes a verified folder; `backend.c_controller` is the
C twin ``trial --backend c`` runs; `onnx_export` and `weights` write ONNX, .npz and .mat.
"""
