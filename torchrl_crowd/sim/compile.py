"""``torch.compile`` where it pays: one switch (``True`` / ``False`` / ``"auto"``) for the batched kernels.

The kernels of this library (the ray cast, the ORCA solver, the social force) are pure tensor
functions: eager they cost a fixed Python overhead per op plus memory-bound temporaries, compiled
they fuse into a few vectorised loops but cost seconds of compilation per input shape. Compiling
pays only for large batches, so ``"auto"`` compiles when the work of one call (a size the caller
defines: rays, deciding agents) reaches a threshold measured in ``docs/benchmarks.md``, and stays
eager below it. A compilation that fails falls back to the eager function with one warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import torch

COMPILE_CHOICES = (True, False, "auto")

_announced: set[str] = set()


class CompileNotice(UserWarning):
    """One line saying that a kernel is being compiled (the first call then takes seconds)."""


def check_compile_choice(name: str, value) -> bool | str:
    """Returns ``value`` after checking it is ``True``, ``False`` or ``"auto"``.

    Raises:
        ValueError: naming the parameter and the accepted values.
    """
    if value is True or value is False or value == "auto":
        return value
    raise ValueError(f"{name} must be True, False or 'auto', got {value!r}")


def batch_innermost(tensor: torch.Tensor) -> torch.Tensor:
    """The same ``[B, …]`` values with the batch dimension innermost in memory (a copy).

    ``torch.compile`` orders its loops by the inputs' strides: with the batch innermost it
    vectorises over ``B`` instead of over short trailing dimensions (2 coordinates, a few agents
    or walls), 3–10× faster on CPU for the social force and the collision distances
    (``docs/benchmarks.md``).
    """
    return tensor.movedim(0, -1).contiguous().movedim(-1, 0)


class MaybeCompiled:
    """A tensor function run eagerly or through ``torch.compile``, decided per call.

    Args:
        fn: the eager function.
        name: shown in the notice and in the fallback warning.
        mode: ``True`` (always compile), ``False`` (never) or ``"auto"`` (compile when the
            ``size`` given to :meth:`__call__` is at least ``min_size``).
        min_size: threshold of ``"auto"``, in the caller's unit of work.
        dynamic: passed to ``torch.compile`` (``False``: one specialised kernel per shape;
            ``None``: torch's automatic dynamic shapes after the first recompilation).
        batch_innermost: give the compiled kernel its tensor arguments (``[B, …]``, at least 2-D) as
            :func:`batch_innermost` copies: for kernels over short trailing dimensions.

    Example:
        >>> square = MaybeCompiled(lambda x: x * x, "square", mode="auto", min_size=10**6)
        >>> square(4, torch.ones(4))  # below the threshold: eager, no compilation
        tensor([1., 1., 1., 1.])
    """

    def __init__(self, fn: Callable, name: str, mode: bool | str = "auto", min_size: int = 0,
                 dynamic: bool | None = False, batch_innermost: bool = False) -> None:
        self.fn = fn
        self.batch_innermost = batch_innermost
        self.name = name
        self.mode = check_compile_choice(f"{name}: compile mode", mode)
        self.min_size = int(min_size)
        self.dynamic = dynamic
        self._compiled = None
        self.failed = False

    def uses_compiled(self, size: int) -> bool:
        """Whether a call with this work ``size`` runs the compiled kernel."""
        if self.failed or self.mode is False:
            return False
        return self.mode is True or size >= self.min_size

    def __call__(self, size: int, *args, **kwargs):
        """``fn(*args, **kwargs)``, compiled when :meth:`uses_compiled` says so."""
        if not self.uses_compiled(size):
            return self.fn(*args, **kwargs)
        if self._compiled is None:
            if self.name not in _announced:
                _announced.add(self.name)
                reason = "compile=True" if self.mode is True else f"auto: size {size} >= {self.min_size}"
                warnings.warn(f"torchrl_crowd: compiling {self.name} ({reason}); the first call takes seconds to "
                              "minutes", CompileNotice, stacklevel=3)
            self._compiled = torch.compile(self.fn, dynamic=self.dynamic)
        if self.batch_innermost:
            args = tuple(batch_innermost(a) if isinstance(a, torch.Tensor) and a.ndim > 1 else a for a in args)
        try:
            return self._compiled(*args, **kwargs)
        except Exception as error:  # noqa: BLE001 - any compiler failure; a genuine bug re-raises eagerly below
            self.failed = True
            warnings.warn(f"torchrl_crowd: torch.compile of {self.name} failed ({type(error).__name__}: "
                          f"{str(error).splitlines()[0] if str(error) else ''}); running it eagerly from now on",
                          RuntimeWarning, stacklevel=3)
            return self.fn(*args, **kwargs)
