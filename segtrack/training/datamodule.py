"""``MotsDataModule``: windows of consecutive frames from a dataset in the KITTI MOTS layout.

Training windows come from ``segtrack.data.window_dataset.MotsWindowDataset`` over the train
seqmap (every ``stride``-th frame a start, augmentation drawn once per window). Validation runs
the inference pipeline, so the val dataloader yields whole sequences
(:class:`segtrack.training.validation.ValSequence`, one per batch, frames read in order while the
network streams over them); under DDP Lightning's distributed sampler gives each rank a share.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Iterator, Optional

import numpy as np
import torch
from lightning.pytorch import LightningDataModule
from torch.utils.data import DataLoader, Dataset, Sampler

from segtrack.data.augment import IDENTITY, WindowAugment
from segtrack.data.window_dataset import MotsWindowDataset, collate_windows
from segtrack import synth
from segtrack.training.validation import ValSequence


class EpochReplaySampler(Sampler[tuple[int, int]]):
    """Yields ``(epoch, index)`` keys: the order is a pure function of ``(seed, epoch)``.

    Lightning calls :meth:`set_epoch` at each epoch start. After a mid-epoch resume, ``resume``
    (set from the checkpoint) drops the windows the interrupted run already trained on, once,
    so the resumed epoch sees exactly the windows, in the order, the uninterrupted run saw.
    """

    def __init__(self, size: int, shuffle: bool, seed: int) -> None:
        self.size = int(size)
        self.shuffle = shuffle
        self.seed = int(seed)
        self.epoch = 0
        self.resume: Optional[tuple[int, int]] = None  # (epoch, windows to skip) after a resume

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def order(self, epoch: int) -> np.ndarray:
        if not self.shuffle:
            return np.arange(self.size)
        return np.random.default_rng([self.seed, epoch]).permutation(self.size)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        epoch = self.epoch
        # Skip only in the interrupted epoch itself (an end-of-epoch checkpoint resumes into the next).
        skip = self.resume[1] if self.resume is not None and self.resume[0] == epoch else 0
        self.resume = None
        for index in self.order(epoch)[skip:]:
            yield epoch, int(index)

    def __len__(self) -> int:
        return self.size


class ReplayableWindows(Dataset):
    """A window dataset indexed by ``(epoch, index)``; augmentation drawn from ``(seed, epoch, index)``.

    The draw depends only on the key (not on a worker's stream), so a resumed run augments every
    window exactly as the uninterrupted run did, whatever the number of workers.
    """

    def __init__(self, windows: MotsWindowDataset, augment: Optional[dict[str, Any]], seed: int) -> None:
        self.windows = windows
        self.augment = dict(augment) if augment else None
        self.seed = int(seed)

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, key: tuple[int, int]) -> Any:
        epoch, index = key
        params = IDENTITY
        if self.augment is not None:
            rng = np.random.default_rng([self.seed, int(epoch), int(index)])
            params = WindowAugment(**self.augment, generator=rng).sample()
        return self.windows.load_window(self.windows.windows[index], params)


class ValSequences(Dataset):
    """The val sequences of a window dataset's index, as :class:`ValSequence` items (in seqmap order)."""

    def __init__(self, windows: MotsWindowDataset) -> None:
        self.windows = windows
        index = windows.index
        self.sequences: list[ValSequence] = []
        for name in index.sequences:
            first, last = index.frame_range(name)
            frames = [(f, index.image_path(name, f)) for f in range(first, last + 1)]
            ids = [i for i, spec in enumerate(windows.windows) if spec.sequence == name]
            self.sequences.append(ValSequence(name, frames, functools.partial(_windows_of, windows, ids)))

    def __len__(self) -> int:
        return len(self.sequences)

    def __getitem__(self, i: int) -> ValSequence:
        return self.sequences[i]


def _windows_of(dataset: MotsWindowDataset, ids: list[int]) -> Iterator[Any]:
    return (dataset[i] for i in ids)


def _one_sequence(batch: list[ValSequence]) -> ValSequence:
    return batch[0]


class MotsDataModule(LightningDataModule):
    """Train/val window datasets of one dataset root.

    Args:
        root: dataset root in the KITTI MOTS layout (``image_02/``, ``instances_txt/``, ``seqmaps/``).
        train_seqmap / val_seqmap: seqmap paths; relative paths are resolved against ``root``.
        window: frames per window ``T`` (Track R-CNN: 8).
        stride: distance between the starts of consecutive training windows (1 = every frame).
        val_window: frames per network window when validation streams over a sequence (default
            ``window``); recorded in checkpoints as the window ``segtrack track`` uses by default.
        augment: ``segtrack.data.augment.WindowAugment`` parameters (``hflip_prob``,
            ``scale_range``, ``brightness``, ``gamma``, ``seed``); ``None``: no augmentation.
        batch_size: windows per optimiser step (default 1 window of ``T`` frames).
        num_workers: DataLoader worker processes.
        dataset_kwargs: further keyword arguments of ``MotsWindowDataset`` (``scale``, ``max_size``):
            the val predictions are resized back to the annotation size before evaluation.
        generate_procedural: when ``root`` does not exist, create it with
            ``segtrack.synth.generate_procedural(root, **generate_procedural)`` (the demo config).
        generate_replay: when ``root`` does not exist, render the replay dataset there with
            ``segtrack.synth.render_replay(annotations_dir, seqmap, root, scale=..., seed=...)``
            (keys ``annotations_dir``, ``seqmap``, optional ``scale``, ``seed``).
        shuffle: shuffle the training windows each epoch.
        seed: seed of the window order and augmentation (single process: a pure function of
            ``(seed, epoch, window)``, so ``--ckpt_path last`` replays a resumed epoch exactly).
    """

    def __init__(
        self,
        root: str,
        train_seqmap: str = "seqmaps/train.seqmap",
        val_seqmap: str = "seqmaps/val.seqmap",
        window: int = 8,
        stride: int = 1,
        val_window: Optional[int] = None,
        augment: Optional[dict[str, Any]] = None,
        batch_size: int = 1,
        num_workers: int = 0,
        dataset_kwargs: Optional[dict[str, Any]] = None,
        generate_procedural: Optional[dict[str, Any]] = None,
        generate_replay: Optional[dict[str, Any]] = None,
        shuffle: bool = True,
        seed: int = 0,
    ) -> None:
        super().__init__()
        for name, value in (("window", window), ("stride", stride), ("batch_size", batch_size)):
            if int(value) < 1:
                raise ValueError(f"data.init_args.{name}: expected an integer >= 1, got {value!r}")
        if num_workers < 0:
            raise ValueError(f"data.init_args.num_workers: expected >= 0, got {num_workers!r}")
        if val_window is not None and val_window < 1:
            raise ValueError(f"data.init_args.val_window: expected an integer >= 1, got {val_window!r}")
        self.root = Path(root)
        self.train_seqmap = train_seqmap
        self.val_seqmap = val_seqmap
        self.window = int(window)
        self.stride = int(stride)
        self.val_window = int(val_window or window)
        self.augment = dict(augment) if augment else None
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.dataset_kwargs = dict(dataset_kwargs or {})
        self.generate_procedural = dict(generate_procedural) if generate_procedural is not None else None
        self.generate_replay = dict(generate_replay) if generate_replay is not None else None
        if self.generate_procedural is not None and self.generate_replay is not None:
            raise ValueError("data.init_args: give generate_procedural or generate_replay, not both")
        if self.generate_replay is not None:
            missing = [k for k in ("annotations_dir", "seqmap") if k not in self.generate_replay]
            if missing:
                raise ValueError(f"data.init_args.generate_replay: missing {missing} "
                                 "(the KITTI MOTS annotations folder and the seqmap to render)")
        self.shuffle = shuffle
        self.seed = int(seed)
        self.train_set: Optional[MotsWindowDataset] = None
        self.train_sampler: Optional[EpochReplaySampler] = None
        self._resume: Optional[tuple[int, int]] = None
        self.val_set: Optional[ValSequences] = None
        self.val_windows: Optional[MotsWindowDataset] = None

    def _seqmap(self, path: str) -> Path:
        p = Path(path)
        return p if p.is_absolute() else self.root / p

    def prepare_data(self) -> None:
        """Generate the procedural / replay dataset if asked and missing (once per node, rank 0)."""
        if self.root.exists():
            return
        if self.generate_procedural is not None:
            synth.generate_procedural(self.root, **self.generate_procedural)
        elif self.generate_replay is not None:
            opts = dict(self.generate_replay)
            annotations, seqmap = opts.pop("annotations_dir"), opts.pop("seqmap")
            for key, path in (("annotations_dir", annotations), ("seqmap", seqmap)):
                if not Path(path).exists():
                    raise FileNotFoundError(f"data.init_args.generate_replay.{key}: {path} not found")
            synth.render_replay(annotations, seqmap, self.root, **opts)

    def _check_root(self) -> None:
        if not self.root.is_dir():
            hint = ("" if self.generate_procedural or self.generate_replay else
                    " (set data.init_args.generate_procedural or generate_replay to create a dataset there)")
            raise FileNotFoundError(f"data.init_args.root: dataset root {self.root} does not exist{hint}")

    def _validate_augment(self) -> None:
        if self.augment:
            try:
                WindowAugment(**self.augment)
            except (TypeError, ValueError) as err:
                raise ValueError(f"data.init_args.augment: {err}") from err

    def _dataset(self, seqmap: str, window: int, stride: int, augment: Optional[dict[str, Any]]) -> MotsWindowDataset:
        path = self._seqmap(seqmap)
        if not path.is_file():
            raise FileNotFoundError(f"seqmap {path} not found (data.init_args: root={self.root}, seqmap={seqmap})")
        try:
            aug = WindowAugment(**augment) if augment else None
        except (TypeError, ValueError) as err:
            raise ValueError(f"data.init_args.augment: {err}") from err
        return MotsWindowDataset(self.root, path, window=window, stride=stride, augment=aug, **self.dataset_kwargs)

    def setup(self, stage: Optional[str] = None) -> None:
        self._check_root()
        if stage in (None, "fit") and self.train_set is None:
            self._validate_augment()
            # Augmentation is drawn by ReplayableWindows (single process) or the dataset (DDP).
            augment = self.augment if self._distributed() else None
            self.train_set = self._dataset(self.train_seqmap, self.window, self.stride, augment)
            if len(self.train_set) == 0:
                raise ValueError(f"no training windows of {self.window} frames in {self._seqmap(self.train_seqmap)}")
        if stage in (None, "fit", "validate") and self.val_set is None:
            # The annotated windows (checked layout, and the val_loss option's inputs) and, over
            # the same index, one item per whole sequence for the streaming validation.
            self.val_windows = self._dataset(self.val_seqmap, self.val_window, self.val_window, None)
            self.val_set = ValSequences(self.val_windows)

    def _distributed(self) -> bool:
        return self.trainer is not None and self.trainer.world_size > 1

    def train_dataloader(self) -> DataLoader:
        if self.train_set is None:
            self.setup("fit")
        if self._distributed():
            # Lightning swaps in a DistributedSampler (its own per-epoch shuffle); the data
            # order of a resumed epoch is then Lightning's, not replayed.
            return self._loader(self.train_set, shuffle=self.shuffle)
        self.train_sampler = EpochReplaySampler(len(self.train_set), self.shuffle, self.seed)
        if self._resume is not None:
            epoch, batches = self._resume
            self.train_sampler.resume, self._resume = (epoch, batches * self.batch_size), None
        return DataLoader(
            ReplayableWindows(self.train_set, self.augment, self.seed),
            batch_size=self.batch_size,
            sampler=self.train_sampler,
            num_workers=self.num_workers,
            collate_fn=collate_windows,
            persistent_workers=self.num_workers > 0,
            # Worker seeds come from this generator, not the global RNG, so building the loader
            # after a resume does not shift the random stream the network's RoI sampling uses.
            generator=torch.Generator().manual_seed(self.seed),
        )

    def state_dict(self) -> dict[str, Any]:
        """Saved in checkpoints: the epoch and the batches of it already trained on."""
        trainer = self.trainer
        if trainer is None:
            return {}
        progress = trainer.fit_loop.epoch_loop.batch_progress.current
        return {"epoch": int(trainer.current_epoch), "batches_done": int(progress.processed)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if "epoch" in state:
            self._resume = (int(state["epoch"]), int(state.get("batches_done", 0)))

    def val_dataloader(self) -> DataLoader:
        if self.val_set is None:
            self.setup("validate")
        # One sequence per step, read lazily by the step itself (in this process: the network
        # consumes frames as fast as one reader decodes them).
        return DataLoader(self.val_set, batch_size=1, shuffle=False, num_workers=0, collate_fn=_one_sequence)

    def _loader(self, dataset: MotsWindowDataset, shuffle: bool) -> DataLoader:
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            collate_fn=collate_windows,
            persistent_workers=self.num_workers > 0,
        )

