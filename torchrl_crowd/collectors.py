"""Collection in worker processes or on a Ray cluster, through TorchRL's own collectors.

``collector.kind`` picks who steps the training env:

* ``rollout`` (default): the in-process ``env.step_and_maybe_reset`` loop of :func:`torchrl_crowd.train.collect`;
* ``collector``: one in-process :class:`torchrl.collectors.Collector`;
* ``multi_sync``: :class:`torchrl.collectors.MultiSyncCollector`, ``collector.num_workers`` processes on this
  machine;
* ``ray``: :class:`torchrl.collectors.distributed.RayCollector`, ``collector.num_workers`` Ray actors on a local
  cluster (``collector.ray.address`` empty) or on the cluster at that address.

With the two distributed kinds the ``env.num_envs`` envs are split evenly: worker ``w`` builds its own
``[num_envs / num_workers]`` env (the crowd's env, or the robot's env with its crowd inside, zoo models included)
from the recipe with :class:`WorkerEnv`, steps it with its own copy of the policy, and keeps its carried
TensorDict, recurrent state (``rnn_hidden``) included, from one batch to the next. Before every batch the learner's
current weights are sent to every worker. The batches of the workers are concatenated along the env dimension in
worker order, so the learner sees ``[num_envs, rollout_steps]`` exactly as with the in-process loop.

With ``ray`` each actor hands its batch back as NumPy arrays (:class:`ArrayCollector`): Ray stores those in its
shared-memory object store and the learner reads them without a copy, where a pickled TensorDict of torch tensors
is copied into the store by the worker and out of it by the learner (≈ 0.3–0.9 s per 266 MB batch of the DMCA
recipe at 128 envs, measured). The learner then concatenates the shares into one ``[num_envs, rollout_steps]``
batch.

``collector.overlap=true`` lets the workers collect batch ``k + 1`` while the learner updates on batch ``k``. The
workers then act with the weights the learner had before that update (a policy lag of one iteration). With
``loss.clip_anchor=auto`` (the default) the update then centres its clip on the policy at its own start and weights
each sample by the behaviour ratio (decoupled PPO, :class:`~torchrl_crowd.objectives.HAPPOLoss`), so the lag costs
no trust region.
The workers step a copy of the policy that only :class:`WorkerCollection` writes to, between two batches, so an
update in progress never reaches an env step.
"""
from __future__ import annotations

import copy
import importlib.util
import sys
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from torchrl_crowd.recipes import Recipe, load_recipe_dict

__all__ = ["DISTRIBUTED_KINDS", "ArrayCollector", "WorkerEnv", "WorkerCollection", "make_worker_collection",
           "worker_seed", "ray_available", "batch_to_arrays", "arrays_into"]

#: ``collector.kind`` values whose envs live outside the learner's process
DISTRIBUTED_KINDS = ("multi_sync", "ray")


def ray_available() -> bool:
    """``True`` when ``import ray`` would succeed (``collector.kind=ray`` needs it)."""
    return importlib.util.find_spec("ray") is not None


def ignore_sigint() -> None:
    """Run in each worker process: a Ctrl-C in the terminal reaches the whole process group, but only the
    learner's process should act on it (it finishes the iteration, checkpoints, then shuts the workers down)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_seed(seed: int, worker: int, start_iteration: int = 0) -> int:
    """Seed of worker ``worker``'s env and sampling generator for a run of ``run.seed = seed``.

    Worker 0 of a run that starts at iteration 0 uses ``seed`` itself (its env draws the same first scenes as
    the in-process env of the same seed). A run resumed at iteration ``k`` > 0 draws fresh seeds, so its workers
    do not replay the episodes they began with.
    """
    return seed + 10_007 * worker + 1_000_003 * start_iteration


#: what :meth:`ArrayCollector.next_arrays` returns: the root batch size, the batch size of every nested TensorDict
#: (a group's ``[B, T, n]``), and one array per leaf; keys are tuples
ArrayBatch = tuple[tuple[int, ...], dict[tuple[str, ...], tuple[int, ...]], dict[tuple[str, ...], Any]]


def batch_to_arrays(batch: TensorDictBase) -> ArrayBatch:
    """``batch`` as ``(batch_size, {nested key: batch_size}, {leaf key: array})``, each leaf a NumPy array on the CPU
    (a torch tensor where NumPy has no such dtype, e.g. bfloat16). NumPy arrays cross Ray's object store without
    being copied on the way out."""
    nested, arrays = {}, {}
    for key, value in batch.items(include_nested=True):
        key = key if isinstance(key, tuple) else (key,)
        if isinstance(value, TensorDictBase):
            nested[key] = tuple(value.batch_size)
            continue
        value = value.detach().cpu()
        arrays[key] = value if value.dtype == torch.bfloat16 else value.numpy()
    return tuple(batch.batch_size), nested, arrays


def _as_tensor(value) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value
    with warnings.catch_warnings():  # arrays read from Ray's object store are read-only; they are only copied from
        warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
        return torch.from_numpy(value)


def arrays_into(shares: list[ArrayBatch], device: torch.device | str | None = None) -> TensorDictBase:
    """Concatenate the workers' :func:`batch_to_arrays` shares along dim 0 into a new TensorDict.

    Args:
        shares: one share per worker, each ``[B_w, T]`` with the same keys, nested batch sizes past dim 0 and
            trailing shapes.
        device: where the batch is put (``None``: the CPU).

    Returns:
        ``[sum B_w, T]``, worker 0's envs first, every nested TensorDict with its own batch size (dim 0 summed).

    Raises:
        ValueError: the workers' shares differ in keys or in their batch sizes past dim 0.
    """
    size0, nested0, arrays0 = shares[0]
    for w, (size, nested, arrays) in enumerate(shares):
        if (set(arrays) != set(arrays0) or size[1:] != size0[1:]
                or {k: v[1:] for k, v in nested.items()} != {k: v[1:] for k, v in nested0.items()}):
            raise ValueError(f"collector worker {w} returned a batch {size} with keys {sorted(arrays)} where worker 0 "
                             f"returned {size0} with {sorted(arrays0)}: the workers' envs must be built alike.")
    rows = sum(size[0] for size, _, _ in shares)
    batch = TensorDict({}, batch_size=(rows,) + tuple(size0[1:]))
    for key in sorted(nested0, key=len):  # parents before children
        batch.set(key, TensorDict({}, batch_size=(rows,) + tuple(nested0[key][1:])))
    for key in arrays0:
        batch.set(key, torch.cat([_as_tensor(arrays[key]) for _, _, arrays in shares]))
    return batch if device is None else batch.to(device)


class ArrayCollector(Collector):
    """A :class:`torchrl.collectors.Collector` whose :meth:`next_arrays` returns the batch as :func:`batch_to_arrays`
    (what each Ray actor of ``collector.kind=ray`` runs)."""

    def next_arrays(self) -> ArrayBatch:
        """The next batch ``[B_w, T]`` of this worker, as NumPy arrays."""
        batch = self.next()
        if batch is None:
            raise RuntimeError("ArrayCollector: the collector has no frames left to collect (total_frames reached).")
        return batch_to_arrays(batch.exclude("collector"))


class WorkerEnv:
    """Builds one worker's share of the training env from the recipe (picklable; called inside the worker).

    Args:
        recipe: the resolved recipe (``Recipe.to_dict()``).
        worker: this worker's index ``w`` in ``[0, num_workers)``.
        num_workers: number of workers; ``env.num_envs`` must be a multiple of it.
        start_iteration: the iteration the run (re)starts at (see :func:`worker_seed`).

    Calling it builds the env (``[num_envs / num_workers]``) on ``run.device`` and seeds the worker process's
    global torch generator (which samples the policy's actions there) with the worker seed + 2.

    >>> from torchrl_crowd.recipes import load_recipe
    >>> recipe = load_recipe("smoke", ["collector.kind=multi_sync", "collector.num_workers=2"])
    >>> env = WorkerEnv(recipe.to_dict(), worker=1, num_workers=2)()   # what worker 1 steps
    >>> env.batch_size
    torch.Size([16])
    """

    def __init__(self, recipe: dict[str, Any], worker: int, num_workers: int, start_iteration: int = 0) -> None:
        self.recipe, self.worker, self.num_workers, self.start_iteration = recipe, worker, num_workers, start_iteration

    @property
    def seed(self) -> int:
        return worker_seed(self.recipe["run"]["seed"], self.worker, self.start_iteration)

    def __call__(self):
        from torchrl_crowd.recipes import build_env, build_networks, build_robot_env

        recipe = load_recipe_dict(self.recipe, source=f"collector worker {self.worker}")
        num_envs = recipe.env.num_envs // self.num_workers
        torch.manual_seed(self.seed + 2)  # the worker's action noise: distinct per worker, reproducible per seed
        if recipe.run.learner == "robot":
            return build_robot_env(recipe, num_envs=num_envs, seed=self.seed, training=True)
        # the networks only lend their GRU primer; the policy itself comes from the learner
        networks = build_networks(recipe, device=recipe.run.device)
        return build_env(recipe, networks, num_envs=num_envs, seed=self.seed, training=True)


class WorkerCollection:
    """An iterator of ``[num_envs, rollout_steps]`` batches collected by a TorchRL multi-process collector.

    Each ``next()`` sends the current weights of ``policy`` (the learner's module) to every worker, waits for one
    batch per worker and concatenates them along the env dimension. The collector's own bookkeeping
    (``("collector", ...)``: trajectory ids) is dropped so the batch has the keys of the in-process loop.

    With ``overlap=True`` the batch ``next()`` returns was collected while the learner was busy with the previous
    one, and ``next()`` starts the following batch (weights sent first) before it returns: a background thread waits
    for the workers while the caller updates. The collector must then step its own copy of the policy (``policy``
    is only read, between batches), and the returned batch is a copy that the next collection cannot overwrite.

    Args:
        collector: a ``MultiSyncCollector`` (``cat_results=0``) or a ``RayCollector`` (``sync=True``); a Ray one whose
            actors are :class:`ArrayCollector` s is read through their ``next_arrays``.
        policy: the learner's policy module whose weights the workers follow.
        num_envs: total envs ``B``; rollout_steps: ``T``.
        overlap: collect the next batch while the caller works on this one.
        device: where the batches of a Ray collector are assembled (the learner's device).
    """

    def __init__(self, collector, policy: torch.nn.Module, num_envs: int, rollout_steps: int,
                 overlap: bool = False, device: torch.device | str | None = None) -> None:
        self.collector, self.policy = collector, policy
        self.num_envs, self.rollout_steps = num_envs, rollout_steps
        self.overlap, self.device = overlap, device
        self._arrays = isinstance(getattr(collector, "collector_class", None), type) and issubclass(
            collector.collector_class, ArrayCollector)
        self._iterator = None if self._arrays else iter(collector)
        self._prefetch = ThreadPoolExecutor(max_workers=1, thread_name_prefix="collect") if overlap else None
        self._pending: Future | None = None
        self.closed = False

    def __iter__(self) -> "WorkerCollection":
        return self

    def _collect(self, fresh: bool = False) -> TensorDictBase:
        """One batch from the workers with the weights sent last; ``[num_envs, rollout_steps]``.

        ``fresh``: return memory of its own, never a buffer the collector writes the next batch into."""
        if self._arrays:
            import ray

            shares = ray.get([actor.next_arrays.remote() for actor in self.collector.remote_collectors])
            return arrays_into(shares, device=self.device)  # a new batch: nothing the workers write to later
        batch = next(self._iterator)
        batch = batch.reshape(self.num_envs, self.rollout_steps).exclude("collector")  # multi_sync gives [B, T]
        return batch.clone() if fresh else batch

    def _start(self) -> None:
        """Send the learner's weights (the workers are idle now) and start the next batch in the background."""
        self.collector.update_policy_weights_(self.policy)
        self._pending = self._prefetch.submit(self._collect, True)  # buffers are reused by the next batch

    def __next__(self) -> TensorDictBase:
        if not self.overlap:
            self.collector.update_policy_weights_(self.policy)
            return self._collect()
        if self._pending is None:
            self._start()
        batch = self._pending.result()
        self._start()
        return batch

    def worker_pids(self) -> list[int]:
        """Process ids of the workers (for a multi-process collector; Ray: the actors' processes)."""
        procs = getattr(self.collector, "procs", None)
        if procs is not None:
            return [proc.pid for proc in procs]
        import os

        import ray

        return ray.get([actor.__ray_call__.remote(lambda _: os.getpid()) for actor in self.collector.remote_collectors])

    def shutdown(self) -> None:
        """Stop the workers (a local Ray cluster the collector started is shut down as well).

        With ``overlap`` the batch in flight is waited for and dropped first (its episodes are not counted).
        """
        if self.closed:
            return
        self.closed = True
        try:
            if self._pending is not None:
                self._pending.exception()  # wait for the workers to finish the batch; a failure there ends here too
        finally:
            if self._prefetch is not None:
                self._prefetch.shutdown(wait=True)
            self.collector.shutdown()


def make_worker_collection(recipe: Recipe, policy: torch.nn.Module, start_iteration: int = 0) -> WorkerCollection:
    """The ``multi_sync`` or ``ray`` collector of a recipe, wrapped as a :class:`WorkerCollection`.

    Args:
        recipe: a validated recipe with ``collector.kind`` in :data:`DISTRIBUTED_KINDS`.
        policy: the learner's policy module (its weights are copied to the workers before every batch).
        start_iteration: the iteration the run starts at (a resumed run's workers draw fresh seeds).

    Raises:
        ValueError: ``collector.kind`` is not a distributed kind.
    """
    cfg = recipe.collector
    if cfg.kind not in DISTRIBUTED_KINDS:
        raise ValueError(f"make_worker_collection: collector.kind={cfg.kind!r} collects in-process; expected one of "
                         f"{DISTRIBUTED_KINDS}.")
    workers = cfg.num_workers  # the recipe checked that it divides env.num_envs (and that Ray imports)
    num_envs, steps = recipe.env.num_envs, cfg.rollout_steps
    resolved = recipe.to_dict()
    factories = [WorkerEnv(resolved, w, workers, start_iteration) for w in range(workers)]
    # without overlap the workers may read the learner's own (shared-memory) weights: they are idle during updates
    behaviour = copy.deepcopy(policy) if cfg.overlap else policy
    device = recipe.run.device
    common = dict(frames_per_batch=num_envs * steps, split_trajs=False,
                  exploration_type=ExplorationType.RANDOM, device=device)
    if cfg.kind == "multi_sync":
        from torchrl.collectors import MultiSyncCollector

        collector = MultiSyncCollector(
            factories, behaviour, total_frames=-1, cat_results=0, use_buffers=True, num_threads=torch.get_num_threads(),
            num_sub_threads=cfg.worker_threads, auto_register_policy_transforms=False, init_fn=ignore_sigint, **common)
    else:
        from torchrl.collectors.distributed import RayCollector

        ray_cfg = resolved["collector"]["ray"]
        init = {"address": ray_cfg["address"] or None, "include_dashboard": False, "log_to_driver": False}
        if not ray_cfg["address"]:  # a local cluster sized for these workers
            init["num_cpus"] = max(1, int(round(workers * ray_cfg["num_cpus_per_worker"])))
        remote = {"num_cpus": ray_cfg["num_cpus_per_worker"], "num_gpus": ray_cfg["num_gpus_per_worker"]}
        collector = RayCollector(
            factories, behaviour, num_collectors=workers, sync=True, collector_class=ArrayCollector,
            total_frames=sys.maxsize,  # RayCollector reads -1 as "nothing to collect"; the train loop decides when to stop
            collector_kwargs={"auto_register_policy_transforms": False}, ray_init_config=init,
            remote_configs=remote, **common)
    return WorkerCollection(collector, policy, num_envs, steps, overlap=cfg.overlap, device=device)
