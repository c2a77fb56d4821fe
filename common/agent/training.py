"""The learner's state: model, optimizer, version and frame counters, and its checkpoint.

Services and the single-process reference both train through `Trainer.train`, so the
distributed system and the reference run the same A2C code.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import torch

from common.rl import a2c
from common.rl.model import ACModel, ModelConfig, parameters_to_arrays, resolve_device
from common.rl.rollout import Rollout
from common.runtime import checkpoint, run_folder
from common.runtime.config import build, to_dict
from common.wire import messages


class Trainer:
    def __init__(self, model_cfg: ModelConfig, a2c_cfg: a2c.A2CConfig, seed: int = 0, device: str = "cpu"):
        torch.manual_seed(seed)  # on the CPU first, so that every device starts from the same weights
        self.model_cfg = model_cfg
        self.a2c_cfg = a2c_cfg
        self.model = ACModel(model_cfg).to(resolve_device(device, "device"))
        self.optimizer = a2c.make_optimizer(self.model.parameters(), a2c_cfg)
        self.version = 0
        self.frames = 0
        self.updates = 0

    def train(self, rollouts: list[Rollout], *, vtrace: bool) -> dict[str, float]:
        """One A2C update on the rollouts joined along B; the version goes up by one.

        Raises FloatingPointError, with the weights unchanged, if the gradient is not finite.
        """
        batch = a2c.concat_rollouts(rollouts) if len(rollouts) > 1 else rollouts[0]
        try:
            stats = a2c.update(self.model, self.optimizer, batch, self.a2c_cfg, vtrace=vtrace)
        except RuntimeError as exc:
            if "non-finite" not in str(exc):
                raise
            self.optimizer.zero_grad()  # clip_grad_norm_ refused before the optimizer step
            raise FloatingPointError(str(exc)) from None
        self.version += 1
        self.updates += 1
        self.frames += batch.frames
        return stats

    def weights(self, mode: str) -> messages.Weights:
        """The weights message for workers of a learner in `mode` (sync, pipelined or async)."""
        return messages.make_weights(self.version, self.frames, parameters_to_arrays(self.model), mode != "async",
                                     pipeline=mode == "pipelined", frames_per_env=self.a2c_cfg.frames_per_env)

    def params_finite(self) -> bool:
        return all(math.isfinite(float(p.sum())) for p in self.model.parameters())

    def save(self, run_dir: Path) -> Path:
        path = Path(run_dir) / run_folder.CHECKPOINT
        checkpoint.save_torch(path, {
            "model": self.model.state_dict(),
            "model_config": to_dict(self.model_cfg),
            "optimizer": self.optimizer.state_dict(),
            "version": self.version,
            "frames": self.frames,
            "updates": self.updates,
        })
        return path

    def snapshot(self, run_dir: Path) -> Path:
        """Keep the model as it is now in snapshots/frames-<frames>.pt, with the wall-clock time."""
        return save_snapshot(Path(run_dir) / run_folder.SNAPSHOTS, self.model, self.version, self.frames)

    def load(self, path: Path) -> None:
        state, saved = read_checkpoint(path)
        check_model(path, self.model_cfg, saved)
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.version, self.frames, self.updates = int(state["version"]), int(state["frames"]), int(state["updates"])


def read_checkpoint(path: str | Path) -> tuple[dict, ModelConfig | None]:
    """A checkpoint's contents and the model options it keeps (None in one written before they were
    kept); ValueError if the file is not a checkpoint."""
    try:
        state = checkpoint.load_torch(path)
        state["model"], int(state["version"]), int(state["frames"])
        saved = build(ModelConfig, state["model_config"], "model") if "model_config" in state else None
    except Exception as exc:  # torch raises a different kind for each way a file is not a checkpoint
        detail = " ".join(str(exc).split())[:200]
        raise ValueError(f"{path} is not a checkpoint of tscl's learner ({type(exc).__name__}: {detail})") from None
    return state, saved


def check_model(path: str | Path, model_cfg: ModelConfig, saved: ModelConfig | None) -> None:
    """ValueError naming the options that differ if the checkpoint at `path` keeps `saved`, another
    model than `model_cfg`; one written before checkpoints kept their options is left to load_state_dict."""
    if saved is None:
        return
    ours, theirs = to_dict(model_cfg), to_dict(saved)
    differ = [f"{key} = {theirs[key]!r} there, {value!r} here" for key, value in ours.items() if theirs[key] != value]
    if differ:
        raise ValueError(f"{path} holds another model than the [model] config gives ({'; '.join(differ)}): resume "
                         f"with the run's [model] table (its config.json), or start a new run folder")


def check_resume(run_dir: str | Path, model_cfg: ModelConfig) -> None:
    """Before resuming a run: its checkpoint, if any, must hold the model the config gives, or the
    learner would fail at every restart (ValueError naming the options that differ)."""
    path = Path(run_dir) / run_folder.CHECKPOINT
    if path.is_file():
        check_model(path, model_cfg, read_checkpoint(path)[1])


def save_snapshot(folder: Path, model: ACModel, version: int, frames: int) -> Path:
    """Write a model-only checkpoint named by its frames (what `load_model` reads), atomically."""
    path = Path(folder) / f"frames-{frames:012d}.pt"
    checkpoint.save_torch(path, {"model": model.state_dict(), "model_config": to_dict(model.cfg), "version": version,
                                 "frames": frames, "time": time.time()})
    return path


def load_model(path: str | Path, model_cfg: ModelConfig) -> tuple[ACModel, int, int]:
    """(model, version, frames) from a checkpoint, for evaluation; ValueError if it is not one, or
    holds another model. The checkpoint's own [model] options are used where it has them;
    `model_cfg` is for checkpoints written before they were saved."""
    state, saved = read_checkpoint(path)
    model = ACModel(saved if saved is not None else model_cfg)
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:
        detail = " ".join(str(exc).split())  # torch lists missing, unexpected and mis-shaped tensors, line by line
        raise ValueError(f"checkpoint {path} holds another model than the [model] config given (a run's model is "
                         f"in its config.json; pass the run's --config): {detail[:400]}") from None
    return model.eval(), int(state["version"]), int(state["frames"])
