"""Rerun views of everything the workbench produces: the only package that imports rerun.

- `stream`: an explicit `RecordingStream` for ``--viewer off|save=FILE.rrd|serve[=PORT]|
  web[=PORT]|connect[=URL]|spawn`` (nothing global; ``serve`` and ``web`` bind 127.0.0.1 unless
  ``--bind`` says otherwise).
- `web`: the web viewer bundled in rerun-sdk, served offline from this process; `network`:
  the ``--bind`` address, port checks and the URLs to print.
- `entities`: entity paths derived from the channel definitions (`workbench.signals`).
- `blueprints`: every default layout, built in one place.
- `session`: session logs (one or several side by side) and live blocks, columnar
  (``send_columns``): never one ``log`` call per sample.
- `model`: a model artifact on its data — free run and one step against the measurement.
"""
