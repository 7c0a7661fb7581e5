"""SB3 callbacks: the normalisation saved with the best model, the best genome of RL over the genome."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.callbacks import BaseCallback


class SaveVecNormalize(BaseCallback):
    """On a new best evaluation, save the training env's normalisation next to the best model."""

    def __init__(self, path: Path):
        super().__init__()
        self.path = Path(path)

    def _on_step(self) -> bool:
        norm = self.model.get_vec_normalize_env()
        if norm is not None:
            norm.save(str(self.path))
        return True


class BestGenome(BaseCallback):
    """Keeps the best genome any ``NaoCPG-v0`` step evaluated (envs made with ``record_genome=True``),
    and every ``every`` evaluations a history row ``(evaluations, best reward so far, mean reward of the last ones)``."""

    def __init__(self, every: int = 50):
        super().__init__()
        if int(every) != every or every < 1:
            raise ValueError(f"every must be a positive integer, got {every!r}")
        self.every = int(every)
        self.best_reward = -np.inf
        self.best_genome: NDArray[np.float64] | None = None
        self.best_info: dict[str, Any] = {}
        self.evaluations = 0
        self.history: list[tuple[int, float, float]] = []
        self._batch: list[float] = []

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            ep = info.get("episode")
            if ep is None or "genome" not in info:
                continue
            r = float(ep["r"])  # the Monitor's raw reward, whatever normalisation is on
            self.evaluations += 1
            self._batch.append(r)
            if r > self.best_reward:
                self.best_reward, self.best_genome = r, np.asarray(info["genome"], dtype=float).copy()
                self.best_info = {k: v for k, v in info.items()
                                  if k not in ("genome", "episode", "terminal_observation", "TimeLimit.truncated")}
            if self.evaluations % self.every == 0:
                self.history.append((self.evaluations, float(self.best_reward), float(np.mean(self._batch))))
                self._batch = []
        return True
