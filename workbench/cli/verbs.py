"""The parser every verb is built with: argparse that keeps what it accepts as data.

A recipe stage is a command line written as TOML, so the pipeline must know each command's
options, which are flags and which repeat, and which files it reads and writes. `VerbParser`
records its arguments as they are added and each verb declares its files right beside them
(`declare`); `verbs` hands the pipeline the result, with no second copy of any verb's options.
"""

from __future__ import annotations

import argparse

from workbench.pipeline.recipe import Io, Verb

RUNNER_OWNED = frozenset({"help", "workspace", "force"})  # a recipe never sets these itself


class VerbParser(argparse.ArgumentParser):
    """An `argparse.ArgumentParser` that records its actions, its sub-commands and the files
    its command reads and writes."""

    def __init__(self, *args, **kwargs):
        self.recorded: list[tuple[argparse.Action, bool]] = []  # (action, repeats)
        self.children: dict[str, VerbParser] = {}
        self.io: Io | None = None
        for parent in kwargs.get("parents", []):
            self.recorded += getattr(parent, "recorded", [])
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs) -> argparse.Action:
        action = super().add_argument(*args, **kwargs)
        self.recorded.append((action, kwargs.get("action") in ("append", "extend")))
        return action

    def add_argument_group(self, *args, **kwargs):
        return self._recording(super().add_argument_group(*args, **kwargs))

    def add_mutually_exclusive_group(self, **kwargs):
        return self._recording(super().add_mutually_exclusive_group(**kwargs))

    def _recording(self, group):
        """``group`` with its ``add_argument`` recorded here too."""
        add = group.add_argument

        def recorded(*a, **k):
            action = add(*a, **k)
            self.recorded.append((action, k.get("action") in ("append", "extend")))
            return action
        group.add_argument = recorded
        return group

    def add_subparsers(self, **kwargs):
        kwargs.setdefault("parser_class", VerbParser)
        action = super().add_subparsers(**kwargs)
        make = action.add_parser

        def add_parser(name, **k):
            child = make(name, **k)
            self.children[name] = child
            return child
        action.add_parser = add_parser
        return action

    def declare(self, *, reads=(), datasets=(), writes=(), dataset_out=False,
                set_models=()) -> None:
        """What this command reads and writes: option names (without dashes) or `ARGS`."""
        self.io = Io(tuple(reads), tuple(datasets), tuple(writes), dataset_out, tuple(set_models))

    def verb(self, name: str) -> Verb:
        """This command as a recipe sees it."""
        options, flags, repeatable, owned = set(), set(), set(), set()
        for action, repeats in self.recorded:
            for opt in action.option_strings:
                if not opt.startswith("--"):
                    continue
                key = opt[2:]
                if key in RUNNER_OWNED:
                    owned.add(key)
                    continue
                options.add(key)
                if action.nargs == 0:
                    flags.add(key)
                if repeats:
                    repeatable.add(key)
        return Verb(name, frozenset(options), frozenset(flags), frozenset(repeatable),
                    frozenset(owned), self.io)


def leaves(parser: VerbParser, prefix: str = "") -> dict[str, VerbParser]:
    """Every command under ``parser`` by its full name (``datasets create``)."""
    if not parser.children:
        return {prefix: parser}
    out: dict[str, VerbParser] = {}
    for name, child in parser.children.items():
        out.update(leaves(child, f"{prefix} {name}".strip()))
    return out


def verbs(parser: VerbParser, *, excluded: frozenset[str] = frozenset({"run"})) -> dict[str, Verb]:
    """Every command a recipe may name (a recipe may not recurse into ``run``)."""
    return {name: p.verb(name) for name, p in leaves(parser).items() if name not in excluded}
