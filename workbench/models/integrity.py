"""What a model folder must prove before any kernel sees its numbers.

A model folder is data from somewhere else (a colleague, a paper's repository): `model.json`
lists every file training wrote with its SHA-256 and every weight array with its shape; loading
re-hashes the files, refuses one that is missing, changed or not listed, reads the weights with
numpy's pickle-free `.npz` reader, and checks every array's shape against both the listing and
what the family's config implies, and that every value is finite. A one-element ``theta`` that
would make a kernel read out of bounds, or a flipped exponent bit, is refused with what differs.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from workbench.errors import LogFormatError
from workbench.provenance import sha256_file as sha256

WEIGHTS = "weights.npz"
MANIFEST = "model.json"
MAX_JSON_BYTES = 16 << 20  # a model.json is kilobytes; refuse to parse a huge one
WEIGHT_SUFFIXES = (".npz", ".pt", ".pth", ".safetensors", ".bin", ".onnx", ".pkl", ".pickle")


def listing(folder: Path, names: list[str]) -> dict[str, dict]:
    """The ``files`` entry of model.json: each file's SHA-256 and size."""
    return {n: {"sha256": sha256(folder / n), "bytes": (folder / n).stat().st_size}
            for n in names}


def read_manifest(folder: Path) -> dict:
    """model.json as a dict, or a refusal that names the file and what is wrong."""
    meta = folder / MANIFEST
    if not meta.is_file():
        raise LogFormatError(f"{folder}: no {MANIFEST}; is it a model folder (models/NAME)?")
    if meta.stat().st_size > MAX_JSON_BYTES:
        raise LogFormatError(f"{meta}: {meta.stat().st_size} bytes is not a model description")
    try:
        doc = json.loads(meta.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise LogFormatError(f"{meta}: not JSON ({exc})") from exc
    if not isinstance(doc, dict):
        raise LogFormatError(f"{meta}: expected a JSON object, got {type(doc).__name__}")
    return doc


def check_files(folder: Path, doc: dict) -> None:
    """Every listed file present with its recorded hash; no unlisted weight file beside them."""
    files = doc.get("files")
    if not isinstance(files, dict) or WEIGHTS not in files:
        raise LogFormatError(f"{folder / MANIFEST}: lists no files with their hashes "
                             f"(a model folder written by this version lists {WEIGHTS})")
    for name, entry in files.items():
        path = folder / str(name)
        if Path(str(name)).name != name or not isinstance(entry, dict):
            raise LogFormatError(f"{folder / MANIFEST}: bad file entry {name!r}")
        if not path.is_file():
            raise LogFormatError(f"{path}: missing (model.json lists it); the folder is "
                                 "incomplete — copy it whole or train again")
        if sha256(path) != entry.get("sha256"):
            raise LogFormatError(f"{path}: its SHA-256 differs from the one model.json records; "
                                 "the file was changed after training — refused")
    for path in folder.iterdir():
        if path.suffix.lower() in WEIGHT_SUFFIXES and path.name not in files:
            raise LogFormatError(f"{path}: a weight file model.json does not list; this folder "
                                 "was changed after training (remove it, or train again)")


def read_weights(folder: Path, doc: dict) -> dict[str, np.ndarray]:
    """The weight arrays, pickle-free, as float64; their shapes as listed, values finite."""
    path = folder / WEIGHTS
    listed = doc.get("arrays")
    if not isinstance(listed, dict):
        raise LogFormatError(f"{folder / MANIFEST}: lists no weight arrays and shapes")
    try:
        with np.load(path, allow_pickle=False) as npz:
            weights = {k: np.asarray(npz[k], dtype=np.float64) for k in npz.files}
    except (ValueError, OSError, zipfile.BadZipFile, KeyError) as exc:
        raise LogFormatError(f"{path}: not a numpy weights archive ({exc})") from exc
    if set(weights) != set(listed):
        raise LogFormatError(f"{path}: holds {sorted(weights)}, model.json lists "
                             f"{sorted(listed)}")
    for name, array in weights.items():
        shape = listed[name].get("shape") if isinstance(listed[name], dict) else None
        if list(array.shape) != shape:
            raise LogFormatError(f"{path}: {name} has shape {list(array.shape)}, model.json "
                                 f"lists {shape}")
        if not np.all(np.isfinite(array)):
            raise LogFormatError(f"{path}: {name} holds non-finite values")
    return weights


def check_shapes(where: str, weights: dict[str, np.ndarray],
                 expected: dict[str, tuple[int, ...]]) -> None:
    """Each array as the family's config implies (what a kernel will index)."""
    for name, shape in expected.items():
        if name not in weights:
            raise LogFormatError(f"{where}: no weight array {name!r}")
        if tuple(weights[name].shape) != tuple(shape):
            raise LogFormatError(f"{where}: {name} has shape {list(weights[name].shape)}; "
                                 f"its config needs {list(shape)}")
