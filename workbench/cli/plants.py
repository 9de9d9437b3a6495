"""``workbench plants``: list the simulator presets and show their parameters and sources."""

from __future__ import annotations

from workbench.cli.common import print_json
from workbench.config import to_dict
from workbench.errors import UnknownPlantError


def add(sub, parents) -> None:
    p = sub.add_parser("plants", help="list simulator presets, show their parameters",
                       description=__doc__)
    verbs = p.add_subparsers(dest="plants_verb", metavar="ACTION", required=True)
    ls = verbs.add_parser("list", help="the presets", parents=parents)
    ls.add_argument("--json", action="store_true",
                    help="print the presets as JSON: name, summary, command range, rate")
    ls.set_defaults(run=run_list)
    show = verbs.add_parser("show", help="a preset's parameters and where they come from",
                            parents=parents)
    show.add_argument("name", help="a preset (see: workbench plants list)")
    show.add_argument("--json", action="store_true", help="print the parameters as JSON")
    show.set_defaults(run=run_show)


def run_list(args) -> int:
    from workbench.plants import PRESETS, preset_plant

    infos = {name: preset_plant(name).info for name in PRESETS}
    if args.json:
        print_json([{"name": name, "summary": preset.summary,
                     "command_range_v": [infos[name].command_min_v, infos[name].command_max_v],
                     "rate_hz": infos[name].rate_hz} for name, preset in PRESETS.items()])
        return 0
    for name, preset in PRESETS.items():
        info = infos[name]
        print(f"{name:<15} {preset.summary}")
        print(f"{'':<15} {info.command_min_v:g}…{info.command_max_v:g} V, "
              f"{info.rate_hz:g} Hz default control rate")
    print("\nyour own plant: --plant py:MODULE:CLASS (docs/plants.md)")
    return 0


def run_show(args) -> int:
    from workbench.plants import PRESETS, preset_plant

    preset = PRESETS.get(args.name)
    if preset is None:
        raise UnknownPlantError(f"unknown preset {args.name!r}; presets: {', '.join(PRESETS)}")
    info = preset_plant(args.name).info
    data = {"name": preset.name, "summary": preset.summary, "parameters": to_dict(preset.params),
            "derived": info.parameters.get("derived"), "sources": preset.sources}
    if args.json:
        print_json(data)
        return 0
    print(f"{preset.name}: {preset.summary}")
    _print_tree(data["parameters"], "  ")
    print("  derived:")
    _print_tree(data["derived"] or {}, "    ")
    print("  sources:")
    for key, text in preset.sources.items():
        print(f"    {key}: {text}")
    return 0


def _print_tree(d: dict, indent: str) -> None:
    for k, v in d.items():
        if isinstance(v, dict):
            print(f"{indent}{k}:")
            _print_tree(v, indent + "  ")
        else:
            print(f"{indent}{k} = {v:.6g}" if isinstance(v, float) else f"{indent}{k} = {v}")
