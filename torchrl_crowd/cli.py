"""Command line: ``torchrl-crowd {demo,train,eval,render,zoo,export,bench} ...`` and ``torchrl-crowd --version``.

Each sub-command is a thin module in :mod:`torchrl_crowd._cli` that parses its arguments and
calls the library; this file only dispatches, so ``torchrl-crowd --help`` stays fast (torch is
imported by the sub-command, not here).

Errors reach the user as one line on stderr, ``torchrl-crowd COMMAND: error: MESSAGE``, whichever
command raised them: a bad recipe or argument value (``RecipeError`` and the library's other
``ValueError`` / ``TypeError`` / ``KeyError``), a file problem (``OSError``: a missing path, a
read-only or full directory), a binary file read as text (``UnicodeDecodeError``), a checkpoint
that does not load, or a diverged training run exit with status 2; anything else is reported as
an internal error with status 1, and Ctrl-C outside training with 130. ``--traceback`` anywhere
on the command line, or ``TORCHRL_CROWD_TRACEBACK=1`` in the environment, shows the full
traceback instead, for debugging.
"""
from __future__ import annotations

import importlib
import os
import sys

#: environment variable that shows full tracebacks (as ``--traceback`` does)
TRACEBACK_ENV = "TORCHRL_CROWD_TRACEBACK"

#: sub-command -> (module, one-line help). Each module exposes ``main(argv: list[str]) -> int``.
SUBCOMMANDS = {
    "demo": ("torchrl_crowd._cli.demo", "simulate a crowd scenario on embedded defaults; write a GIF and a metrics summary"),
    "train": ("torchrl_crowd._cli.train", "train from a recipe: torchrl-crowd train RECIPE [key=value ...] [--out DIR] [--resume] [--print-config]"),
    "eval": ("torchrl_crowd._cli.eval", "evaluate crowd models from a recipe: torchrl-crowd eval RECIPE [--out DIR]"),
    "render": ("torchrl_crowd._cli.render", "render episodes of a checkpoint or crowd model: torchrl-crowd render CHECKPOINT"),
    "zoo": ("torchrl_crowd._cli.zoo", "shipped crowd models: torchrl-crowd zoo {list,export RUN_DIR NAME [--evaluate],table}"),
    "export": ("torchrl_crowd._cli.export", "export a trained robot actor (TorchScript, ONNX): torchrl-crowd export ROBOT [--out DIR]"),
    "bench": ("torchrl_crowd._cli.bench", "run the speed benchmarks: torchrl-crowd bench [env|crowds|train|profile]"),
}


def _usage() -> str:
    lines = ["usage: torchrl-crowd COMMAND [ARGS ...]   (torchrl-crowd --version: the installed version)", "",
             "commands:"]
    lines += [f"  {name:<8}{help_text}" for name, (_, help_text) in SUBCOMMANDS.items()]
    lines += ["", f"errors are printed on one line; --traceback (or {TRACEBACK_ENV}=1) shows the full traceback"]
    return "\n".join(lines)


def _user_error_types() -> tuple[type[BaseException], ...]:
    """The exceptions that mean "this input is wrong" (exit 2), from the library's modules already loaded.

    ``RecipeError`` and ``UnicodeDecodeError`` subclass ``ValueError``; ``CheckpointError`` is a
    ``RuntimeError`` and ``TrainingDiverged`` a ``FloatingPointError``, so they are named here.
    """
    types: list[type[BaseException]] = [OSError, ValueError, TypeError, KeyError, FloatingPointError]
    for module_name, name in (("torchrl_crowd.hooks.checkpoint", "CheckpointError"),
                              ("torchrl_crowd.logging", "LoggerError")):
        module = sys.modules.get(module_name)
        if module is not None and hasattr(module, name):
            types.append(getattr(module, name))
    return tuple(types)


def _one_line(error: BaseException) -> str:
    """The message of ``error`` on one line, with the path of an ``OSError`` and a hint for common ones."""
    if isinstance(error, KeyError) and len(error.args) == 1 and isinstance(error.args[0], str):
        text = error.args[0]  # str(KeyError) would quote it
    elif isinstance(error, OSError) and error.strerror:
        where = f"{error.filename!s}: " if error.filename is not None else ""
        text = f"{where}{error.strerror}"
        hint = {13: "check its permissions, or give another --out", 28: "free disk space, or give another --out",
                30: "give a directory on a writable file system", 2: "check the path",
                20: "a parent of this path is a file, not a directory", 21: "give a file, not a directory"}
        if error.errno in hint:
            text += f". Fix: {hint[error.errno]}."
    else:
        text = str(error)
    text = " ".join(text.split())
    return text or type(error).__name__


def _run(command: str, rest: list[str], show_traceback: bool) -> int:
    """Runs one sub-command; its errors become one line on stderr (see the module docstring)."""
    try:
        module = importlib.import_module(SUBCOMMANDS[command][0])
        return int(module.main(rest) or 0)
    except KeyboardInterrupt:
        if show_traceback:
            raise
        print(f"torchrl-crowd {command}: interrupted", file=sys.stderr)
        return 130
    except Exception as error:  # noqa: BLE001 - the command line's last line of defence
        if show_traceback:
            raise
        if isinstance(error, _user_error_types()):
            print(f"torchrl-crowd {command}: error: {_one_line(error)}", file=sys.stderr)
            return 2
        print(f"torchrl-crowd {command}: internal error: {type(error).__name__}: {_one_line(error)} "
              f"(rerun with --traceback, or {TRACEBACK_ENV}=1, to see where)", file=sys.stderr)
        return 1


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    show_traceback = "--traceback" in argv or os.environ.get(TRACEBACK_ENV, "") not in ("", "0")
    argv = [arg for arg in argv if arg != "--traceback"]
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if argv[0] in ("--version", "-V"):
        from torchrl_crowd import __version__

        print(f"torchrl-crowd {__version__}")
        return 0
    command, rest = argv[0], argv[1:]
    if command not in SUBCOMMANDS:
        print(f"torchrl-crowd: unknown command {command!r}; choose one of {sorted(SUBCOMMANDS)}.\n", file=sys.stderr)
        print(_usage(), file=sys.stderr)
        return 2
    return _run(command, rest, show_traceback)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
