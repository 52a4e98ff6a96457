"""The crowd model ``torchrl-crowd render CHECKPOINT_OR_MODEL`` draws: :func:`load_crowd_model`.

``CHECKPOINT_OR_MODEL`` is a rule-based crowd name (``orca``, ``sfm_a`` … see
``torchrl_crowd.crowds.get``) or the path of a learned crowd checkpoint
(``torchrl_crowd.crowds.LearnedCrowd.load``). The command itself (parsing, writing
``episode_<i>.png`` / ``.gif`` and ``metrics.json``) is :mod:`torchrl_crowd._cli.render`;
``torchrl_crowd.render.cli.main`` still imports it.
"""
from __future__ import annotations

__all__ = ["load_crowd_model"]


def load_crowd_model(spec: str):
    """A crowd model from a rule-based model name or a learned checkpoint.

    Args:
        spec: a rule-based model name (``torchrl_crowd.crowds.get``; unicycle humans, the env's
            default), else anything ``LearnedCrowd.load`` accepts: a checkpoint file, a run
            directory or a name of the package zoo.

    Returns:
        A TensorDict policy writing ``("humans", "action")``.

    Raises:
        FileNotFoundError: ``spec`` is neither a model name nor a checkpoint.
        RuntimeError: ``spec`` is not a model name and this installation has no ``LearnedCrowd``,
            or the checkpoint cannot be loaded.
    """
    from torchrl_crowd import crowds

    try:
        return crowds.get(spec)
    except ValueError as unknown_name:
        name_error = unknown_name
    learned = getattr(crowds, "LearnedCrowd", None)
    if learned is None:
        raise RuntimeError(
            f"{name_error}; a checkpoint cannot be loaded either: torchrl_crowd.crowds has no LearnedCrowd in this installation"
        )
    try:
        return learned.load(spec)
    except FileNotFoundError as missing:
        raise FileNotFoundError(f"{spec!r} is not a rule-based crowd model ({name_error}) and not a checkpoint: {missing}") from missing
    except Exception as error:  # a file that is not a checkpoint: corrupt, wrong format ...
        raise RuntimeError(f"cannot load the crowd checkpoint {spec}: {type(error).__name__}: {error}") from error


def __getattr__(name: str):
    # the command is torchrl_crowd._cli.render (library modules hold no argparse); the old name still imports
    if name == "main":
        from torchrl_crowd._cli.render import main

        return main
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
