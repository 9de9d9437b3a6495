"""The parser every verb is built with: argparse that keeps what it accepts as data.

A recipe stage is a command line written as TOML, so the pipeline must know each command's
options, which are flags and which repeat, and which files it reads and writes. `VerbParser`
records its arguments as they are added and each verb declares its files right beside them
(`declare`); `verbs` hands the pipeline the result, with no second copy of any verb's options.
"""

from __future__ import annotations

import argparse
import difflib

from workbench.pipeline.recipe_model import Io, Verb

RUNNER_OWNED = frozenset({"help", "workspace", "force"})  # a recipe never sets these itself


class Parser(argparse.ArgumentParser):
    """argparse, except that an unknown option is reported by the verb it was given to (its
    usage, not the top level's) with the closest known option, and a mistyped choice (a verb,
    a family) with the closest known choice."""

    def parse_known_args(self, args=None, namespace=None):
        if self._subparsers is None and args is not None:  # a verb: before "required" errors
            unknown = [a for a in _options_in(args) if not self._known(a)]
            if unknown:
                self.error(unrecognized(self, unknown))
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:  # a verb's parser sees its own extras first: the error names that verb
            self.error(unrecognized(self, extras))
        return namespace, extras

    def _known(self, token: str) -> bool:
        name = token.split("=", 1)[0]
        return name in self._option_string_actions or (self.allow_abbrev and any(
            o.startswith(name) for o in self._option_string_actions))

    def _check_value(self, action, value):
        if action.choices is not None and value not in action.choices:
            choices = [str(c) for c in action.choices]
            close = difflib.get_close_matches(str(value), choices, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise argparse.ArgumentError(action, f"invalid choice: {value!r}{hint} (choose "
                                                 f"from {', '.join(choices)})")


def _options_in(args: list[str]) -> list[str]:
    """The ``--long`` tokens of an argument list, up to a bare ``--``."""
    out = []
    for token in args:
        if token == "--":
            break
        if token.startswith("--"):
            out.append(token)
    return out


def unrecognized(parser: argparse.ArgumentParser, extras: list[str]) -> str:
    """``unrecognized arguments: --durationn 1; did you mean --duration?``"""
    known = [o for a in parser._actions for o in a.option_strings if o.startswith("--")]
    hints = []
    for token in extras:
        if token.startswith("--"):
            close = difflib.get_close_matches(token.split("=", 1)[0], known, n=1, cutoff=0.6)
            hints += [c for c in close if c not in hints]
    message = f"unrecognized arguments: {' '.join(extras)}"
    return message + (f"; did you mean {' or '.join(hints)}?" if hints else "")



class VerbParser(Parser):
    """The house `Parser` (errors name the verb and the closest option) that also records its
    actions, its sub-commands and the files its command reads and writes."""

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
