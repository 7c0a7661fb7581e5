"""walk.mp4: the rendered walk has one frame per 1/fps s of the rollout that walk.json scores."""

from __future__ import annotations

import json

import imageio.v2 as imageio
import numpy as np

from nao_cpg_env.paths import asset_path
from nao_cpg_env.population import evaluator_for
from optimizers.protocol import write_walk_video


def test_walk_video_frames_match_the_rollout(tmp_path):
    genome = np.asarray(json.loads(asset_path("genomes", "straight.json").read_text())["genome"])
    path = write_walk_video("straight", genome, tmp_path / "walk.mp4", cycles=1, fps=10)
    evaluator = evaluator_for("straight", n_cycles=1)
    result = evaluator.evaluate(genome[None, :])[0]
    every = int(round(1.0 / (10 * evaluator.dt)))
    steps = evaluator.n_steps if not result["fell"] else None
    frames = imageio.mimread(path, memtest=False)
    if steps is not None:  # a walk that does not fall renders the whole rollout
        assert len(frames) == -(-steps // every)
    assert frames[0].ndim == 3 and frames[0].shape[2] == 3
    assert np.ptp(np.asarray(frames[0], dtype=float)) > 0  # not a blank image
