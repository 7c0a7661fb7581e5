"""The walking table: controllers compared on the robustness benchmark's conditions, with intervals.

Genome entries (the pure CPG) are walked by the robustness benchmark
(:func:`nao_cpg_env.robustness.run_population`): all entries in one batched run, under
:data:`TABLE_CONDITIONS` (benchmark condition names), :data:`TABLE_SEEDS` seeds per condition
from the benchmark's first seed (the same start noise and pushes for every entry), for
:data:`TABLE_CYCLES` cycles. Per entry and condition the table gives the success share
(no fall) with its Wilson 95 % interval and the median gait figures; two entries' success
is called different (:func:`differences`) only where their intervals are disjoint.

Entries with a residual *policy* cannot run on the batched benchmark yet (that needs the
closed-loop controller seam of the feedback work): they, and the genome under each, are
walked in ``NaoCPGResidual-v0`` (the online CPG; no policy means the pure CPG) for
``n_cycles`` cycles with and without random pushes; episode ``i`` is reset with seed
``seed + i``, so the same seeds give the same pushes to every controller compared. Their
falls carry a Wilson interval too. Figures per episode (:data:`METRICS`), measured over the
walking window (end of settling to the end of the episode or the fall) by
:func:`nao_cpg_env.envs.walking.walking_metrics`:

- ``forward_distance``: torso displacement along the initial heading, m;
- ``falls``: 1 if the robot fell (or the physics failed), else 0;
- ``survival_time``: seconds from the reset to the fall, the episode length if none;
- ``energy``: integral of the summed absolute actuator power, J;
- ``lateral_drift``: displacement perpendicular to the initial heading (left +), m;
- the gait-quality figures of :data:`GAIT_METRICS` (:func:`nao_cpg_env.envs.walking.gait_figures`
  and :func:`~nao_cpg_env.envs.walking.actuator_figures`), sampled once per control step
  (20 ms; the batched evaluator and the robustness benchmark sample every physics step).

No torch here: a residual policy is loaded by :func:`optimizers.rl.load_policy`
(lazily, only when a table entry needs one).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.paper import GAIT_PERIOD

#: Figures reported per condition (mean and sd over episodes).
METRICS: tuple[str, ...] = ("forward_distance", "falls", "survival_time", "energy", "lateral_drift")
#: Gait-quality figures reported per condition beside :data:`METRICS`.
GAIT_METRICS: tuple[str, ...] = (
    "lateral_drift_per_metre", "clearance_min_mm_left", "clearance_min_mm_right", "slip_mm_per_cycle_left",
    "slip_mm_per_cycle_right", "swing_count_left", "swing_count_right", "double_support_fraction",
    "step_length_asymmetry", "foot_contact_time", "cost_of_transport", "torque_saturation_max", "peak_speed_ratio_max",
)
#: Gait cycles walked in the comparison's walking table (after stand + transition).
TABLE_CYCLES: int = 10
#: The benchmark conditions of the walking table (names of nao_cpg_env.robustness.DEFAULT_CONDITIONS):
#: no pushes, and the 15 N pushes along and across the heading.
TABLE_CONDITIONS: tuple[str, ...] = ("nominal", "push_15N_sagittal", "push_15N_lateral")
#: Seeds per benchmark condition: 30 runs tell a controller that never falls from one that falls in
#: a fifth of its runs (Wilson 95 %: 30/30 gives [0.89, 1], 24/30 gives [0.63, 0.90]).
TABLE_SEEDS: int = 30
#: Random pushes of the evaluation: horizontal force on the torso (N), every ``PUSH_INTERVAL`` s
#: for ``PUSH_DURATION`` s, direction uniform. 15 N for 0.1 s is an impulse of 1.5 N s, about
#: 0.28 m/s on NAO's 5.3 kg; chosen so that robustness has room to show: the shipped straight
#: genome (GA, fit+walk, seed 4) falls in 4 of 8 10-cycle walks at 15 N, none without pushes.
TABLE_PUSH_MAGNITUDE: float = 15.0
PUSH_INTERVAL: float = 2.0
PUSH_DURATION: float = 0.1
#: Episode seeds start here unless told otherwise.
DEFAULT_SEED: int = 1000
#: Conditions of the walking table, in column order.
CONDITIONS: tuple[str, ...] = ("no_push", "push")

Policy = Callable[[NDArray[np.float64]], ArrayLike]


@dataclass(frozen=True)
class WalkSettings:
    """How the walks are run (everything that must be equal between the controllers compared)."""

    gait: str = "straight"
    n_cycles: int = TABLE_CYCLES
    push: bool = False
    push_magnitude: float = TABLE_PUSH_MAGNITUDE
    push_interval: float = PUSH_INTERVAL
    push_duration: float = PUSH_DURATION
    reset_noise_scale: float = 0.0

    def __post_init__(self) -> None:
        if int(self.n_cycles) != self.n_cycles or self.n_cycles < 1:
            raise ValueError(f"n_cycles must be a positive integer, got {self.n_cycles!r}")
        if self.push and not self.push_magnitude > 0:
            raise ValueError(f"push needs push_magnitude > 0 N, got {self.push_magnitude!r}")

    def env_kwargs(self) -> dict[str, Any]:
        """``NaoCPGResidual-v0`` keywords of these settings."""
        return dict(gait=self.gait, push_magnitude=float(self.push_magnitude) if self.push else 0.0,
                    push_interval=float(self.push_interval), push_duration=float(self.push_duration),
                    reset_noise_scale=float(self.reset_noise_scale))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def make_walk_env(genome: ArrayLike | None, settings: WalkSettings, render_mode: str | None = None, **env_kwargs: Any):
    """A ``NaoCPGResidual-v0`` driven by ``genome`` whose episode lasts exactly ``settings.n_cycles`` cycles
    after settling and transition (the env's default walk schedule otherwise)."""
    import gymnasium

    import nao_cpg_env  # noqa: F401  (registers the ids)
    from nao_cpg_env.envs.evaluation import TRANSITION_TIME
    from nao_cpg_env.residual_controller import CONTROL_DT

    kwargs = {**settings.env_kwargs(), **env_kwargs}
    control_dt = kwargs.get("control_dt", CONTROL_DT)
    # the episode starts one step before settling ends (the env's first command is made then)
    seconds = control_dt + kwargs.get("transition_time", TRANSITION_TIME) + settings.n_cycles * GAIT_PERIOD
    n_steps = int(round(seconds / control_dt))
    return gymnasium.make("NaoCPGResidual-v0", genome=genome, max_episode_steps=n_steps, render_mode=render_mode, **kwargs)


def walk_episode(env, policy: Policy | None, seed: int, frames: list | None = None, frame_every: int = 1) -> dict[str, float]:
    """One episode of ``env`` (from :func:`make_walk_env`) reset with ``seed``; its figures (see the module docstring).

    ``policy`` ``None`` walks the pure CPG. ``frames``: a list to append a rendered frame to
    at the reset and after every ``frame_every``-th step.
    """
    if int(frame_every) != frame_every or frame_every < 1:
        raise ValueError(f"frame_every must be a positive integer, got {frame_every!r}")
    from nao_cpg_env.envs.rollout import FootSampler
    from nao_cpg_env.envs.walking import (
        actuator_figures, cost_of_transport, gait_figures, lateral_drift_per_metre, walking_metrics,
    )
    from nao_cpg_env.robot import ACTUATOR_NAMES
    from nao_cpg_env.targets import velocity_limits

    base = env.unwrapped
    sample_feet = FootSampler(base.model)
    feet = [sample_feet(base.data)]
    act_f, act_v = [base.data.actuator_force.copy()], [base.data.actuator_velocity.copy()]
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    obs, first = env.reset(seed=int(seed))
    t_reset = float(first["time"])
    # the root free joint's qpos: torso position (3) and quaternion (4)
    root = int(base.model.jnt_qposadr[base.model.joint("root").id])
    pos, quat, power = [base.data.qpos[root : root + 3].copy()], [base.data.qpos[root + 3 : root + 7].copy()], [0.0]
    fell = failed = False
    total_reward, n = 0.0, 0
    if frames is not None:
        frames.append(env.render())
    while True:
        action = zero if policy is None else np.asarray(policy(obs), dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        total_reward += float(reward)
        n += 1
        pos.append(base.data.qpos[root : root + 3].copy())
        quat.append(base.data.qpos[root + 3 : root + 7].copy())
        power.append(float(info["power"]))
        feet.append(sample_feet(base.data))
        act_f.append(base.data.actuator_force.copy())
        act_v.append(base.data.actuator_velocity.copy())
        if frames is not None and n % frame_every == 0:
            frames.append(env.render())
        fell, failed = bool(info["fell"]), bool(info["failed"])
        if terminated or truncated:
            break
    # the walk's figures start where settling ends (the episode starts one step before it)
    start = min(int(round((base.settle_time - t_reset) / base.control_dt)), len(pos) - 1)
    if failed:  # the last sample is not a valid state
        pos, quat, power, feet, act_f, act_v = pos[:-1], quat[:-1], power[:-1], feet[:-1], act_f[:-1], act_v[:-1]
        start = min(start, len(pos) - 1)
    m = walking_metrics(np.array(pos[start:]), np.array(quat[start:]), np.array(power[start:]), base.control_dt)
    channels = [np.array([f[i] for f in feet[start:]]) for i in range(5)]
    g = gait_figures(*channels, base.control_dt, gait_period=GAIT_PERIOD).as_dict()
    a = actuator_figures(np.array(act_f[start:]), np.array(act_v[start:]), np.abs(base.model.actuator_forcerange[:, 1]),
                         velocity_limits(ACTUATOR_NAMES), base.control_dt)
    mass, gravity = float(np.sum(base.model.body_mass)), float(np.linalg.norm(base.model.opt.gravity))
    return {
        **g,
        "lateral_drift_per_metre": lateral_drift_per_metre(m.lateral_drift, m.path_distance),
        "cost_of_transport": cost_of_transport(a["positive_work"], mass, gravity, m.path_distance),
        "torque_saturation_max": float(np.max(a["torque_saturation"])),
        "peak_speed_ratio_max": float(np.max(a["peak_speed_ratio"])),
        "seed": int(seed),
        "forward_distance": m.forward_distance,
        "falls": float(fell or failed),
        "survival_time": n * base.control_dt,
        "energy": m.energy,
        "lateral_drift": m.lateral_drift,
        "path_distance": m.path_distance,
        "yaw": m.yaw,
        "mean_tilt": m.mean_tilt,
        "failed": float(failed),
        "episode_reward": total_reward,
        "steps": n,
    }


def summarise_episodes(episodes: Sequence[Mapping[str, float]], metrics: Sequence[str] = METRICS + GAIT_METRICS) -> dict[str, Any]:
    """``{metric: {"mean", "sd"}}`` over the episodes (sd with ``ddof=0``), plus ``n_episodes`` and the episodes."""
    if not episodes:
        raise ValueError("summarise_episodes needs at least one episode")
    out: dict[str, Any] = {}
    for k in metrics:
        if k not in episodes[0]:
            raise ValueError(f"episodes have no figure {k!r} (they have {sorted(episodes[0])})")
        v = np.array([e[k] for e in episodes], dtype=float)
        out[k] = {"mean": float(v.mean()), "sd": float(v.std())}
    out["n_episodes"] = len(episodes)
    out["episodes"] = [dict(e) for e in episodes]
    return out


def walk(genome: ArrayLike | None, policy: Policy | None = None, *, episodes: int = 5, seed: int = DEFAULT_SEED,
         settings: WalkSettings = WalkSettings(), **env_kwargs: Any) -> dict[str, Any]:
    """:func:`summarise_episodes` of ``episodes`` walks of ``genome`` (+ ``policy``), seeds ``seed, seed + 1, ...``.

    ``genome`` ``None``: the env's default genome. ``env_kwargs`` go to ``NaoCPGResidual-v0``
    (e.g. the ``residual_scale`` a policy was trained with)."""
    if int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    env = make_walk_env(genome, settings, **env_kwargs)
    try:
        runs = [walk_episode(env, policy, seed + i) for i in range(int(episodes))]
    finally:
        env.close()
    return summarise_episodes(runs)


# ---------------------------------------------------------------------------- the table
@dataclass
class WalkEntry:
    """One controller of the walking table: a genome, optionally with a residual policy."""

    genome: NDArray[np.float64]
    policy: Policy | None = None
    #: Extra ``NaoCPGResidual-v0`` keywords the policy needs (e.g. its ``residual_scale``).
    env_kwargs: dict[str, Any] | None = None
    source: str = ""


def genome_entry(path: str | Path, gait: str = "straight") -> WalkEntry:
    """A table entry from a genome file (``result.json`` of an optimizer or ``assets/genomes/*.json``)."""
    from nao_cpg_env.genomes import read_genome

    return WalkEntry(genome=read_genome(path, gait), source=str(path))


def residual_entry(model_path: str | Path) -> WalkEntry:
    """A table entry from a trained residual policy (``model.zip`` of ``scripts/train_residual.py``);
    needs the ``rl`` extra (torch, stable-baselines3)."""
    from optimizers.rl import load_policy

    policy = load_policy(model_path)
    return WalkEntry(genome=policy.genome, policy=policy, env_kwargs=policy.env_kwargs_for_walks(), source=str(model_path))


def best_runs_of_compare(payload: Mapping[str, Any]) -> dict[str, Path]:
    """Per optimizer of a ``scripts/compare.py`` ``summary.json`` payload, the ``result.json`` of its run
    with the lowest ``final_error`` (the optimizer's best genome)."""
    runs = payload.get("runs")
    if not isinstance(runs, list):
        raise ValueError("the compare payload has no 'runs' list (is it scripts/compare.py's summary.json?)")
    best: dict[str, Mapping[str, Any]] = {}
    for i, r in enumerate(runs):
        for key in ("optimizer", "final_error", "out"):
            if key not in r:
                raise ValueError(f"compare run {i} has no {key!r}")
        if r["optimizer"] not in best or r["final_error"] < best[r["optimizer"]]["final_error"]:
            best[r["optimizer"]] = r
    return {name: Path(r["out"]) / "result.json" for name, r in best.items()}


def best_genome_rl_result(paths: Sequence[str | Path]) -> Path:
    """Of several ``scripts/train_genome_rl.py`` ``result.json`` files, the one with the highest reward."""
    if not paths:
        raise ValueError("no RL-over-the-genome result given")
    rewards = {}
    for p in map(Path, paths):
        if not p.is_file():
            raise FileNotFoundError(f"no RL-over-the-genome result at {p}")
        data = json.loads(p.read_text())
        if "reward" not in data:
            raise ValueError(f"{p} has no 'reward' (is it a train_genome_rl.py result.json?)")
        rewards[p] = float(data["reward"])
    return max(rewards, key=rewards.get)


def walking_table(entries: Mapping[str, WalkEntry], *, episodes: int = 5, seed: int = DEFAULT_SEED,
                  gait: str = "straight", n_cycles: int = TABLE_CYCLES, push_magnitude: float = TABLE_PUSH_MAGNITUDE,
                  conditions: Sequence[str] = TABLE_CONDITIONS, seeds: int = TABLE_SEEDS, base_seed: int | None = None,
                  workers: int = 2, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The walking table of ``entries``: ``{"settings", "benchmark": {"rows": {name: {"source",
    "conditions": {condition: summary}, "overall"}}, "differences": ...}, "env": {"rows": {name:
    {"no_push": summary, "push": summary}}}}``.

    Every entry runs on the benchmark (``conditions`` x ``seeds`` from ``base_seed``, default the
    benchmark's first seed, ``n_cycles`` cycles): genomes batched open loop, a trained residual policy
    (:func:`residual_entry`) stepped closed loop through the controller seam, and the genome under
    each policy as ``"<name>: pure CPG"``, all on the same seeds. Entries with a policy, and the genome
    under each, also run in ``NaoCPGResidual-v0`` (``episodes`` walks from ``seed`` without and with
    ``push_magnitude`` pushes)."""
    from nao_cpg_env import robustness as rb

    if not entries:
        raise ValueError("walking_table needs at least one entry")
    names = rb.select_conditions(list(conditions))
    first = rb.BASE_SEED if base_seed is None else int(base_seed)
    genomes = {n: e for n, e in entries.items() if e.policy is None}
    policies = {n: e for n, e in entries.items() if e.policy is not None}
    for name, entry in policies.items():  # the CPG under each policy, on the same seeds
        genomes.setdefault(f"{name}: pure CPG", WalkEntry(genome=entry.genome, source=entry.source))
    # a trained policy (its config.json known) walks the benchmark too, stepped inside the batched physics
    seam = {n: e for n, e in policies.items() if getattr(e.policy, "config", None) is not None}
    table: dict[str, Any] = {"settings": {
        "gait": gait, "n_cycles": n_cycles, "benchmark": {"version": rb.ROBUSTNESS_VERSION, "conditions": [c.name for c in names],
                                                          "seeds": int(seeds), "base_seed": first,
                                                          "confidence": rb.CONFIDENCE},
        "env": {"episodes": episodes, "seed": seed, "push_magnitude": push_magnitude, "push_interval": PUSH_INTERVAL,
                "push_duration": PUSH_DURATION}}}
    if genomes:
        if progress:
            progress(f"benchmark: {len(genomes)} genomes x {len(names)} conditions x {seeds} seeds, {n_cycles} cycles")
        payloads = rb.run_population(np.stack([e.genome for e in genomes.values()]), gait, conditions=names,
                                     seeds=int(seeds), base_seed=first, n_cycles=int(n_cycles), workers=int(workers),
                                     progress=progress)
        rows = {}
        for (name, entry), p in zip(genomes.items(), payloads):
            rows[name] = {"source": entry.source, "cannot_walk": p["cannot_walk"],
                          "conditions": {c["condition"]: c for c in p["conditions"]}, "overall": p["overall"]}
        for name, entry in seam.items():
            from optimizers.rl import residual_spec

            if progress:
                progress(f"benchmark: {name} (residual policy, closed loop) x {len(names)} conditions x {seeds} seeds")
            p = rb.run_controller(residual_spec(entry.policy), conditions=names, seeds=int(seeds), base_seed=first,
                                  n_cycles=int(n_cycles), workers=int(workers), progress=progress)
            rows[name] = {"source": entry.source, "cannot_walk": False,
                          "conditions": {c["condition"]: c for c in p["conditions"]}, "overall": p["overall"]}
        rows = {name: rows[name] for name in [*entries, *(n for n in rows if n not in entries)]}  # entries' order
        table["benchmark"] = {"rows": rows, "differences": differences(rows, [c.name for c in names])}
    if policies:
        env_rows: dict[str, Any] = {}
        for name, entry in policies.items():
            for label, policy in ((name, entry.policy), (f"{name}: pure CPG", None)):
                env_rows[label] = {"source": entry.source}
                for condition in CONDITIONS:
                    settings = WalkSettings(gait=gait, n_cycles=n_cycles, push=condition == "push", push_magnitude=push_magnitude)
                    if progress:
                        progress(f"walking {label} ({condition})")
                    summary = walk(entry.genome, policy, episodes=episodes, seed=seed, settings=settings,
                                   **(entry.env_kwargs or {}))
                    falls = int(round(sum(e["falls"] for e in summary["episodes"])))
                    summary["falls_interval"] = list(rb.wilson_interval(falls, episodes))
                    env_rows[label][condition] = summary
        table["env"] = {"rows": env_rows}
    return table


def table_options(seeds: int | None, n_cycles: int | None) -> dict[str, int]:
    """``walking_table`` keywords of a command's ``--walk-seeds`` / ``--walk-cycles`` (None: the default)."""
    from nao_cpg_env.robustness import MIN_SEEDS

    if seeds is not None and seeds < MIN_SEEDS:
        raise ValueError(f"--walk-seeds must be >= {MIN_SEEDS}: with fewer, a 95 % interval cannot tell a controller "
                         f"that always walks from a coin flip (got {seeds})")
    return {**({} if seeds is None else {"seeds": int(seeds)}), **({} if n_cycles is None else {"n_cycles": int(n_cycles)})}


def differences(rows: Mapping[str, Any], conditions: Sequence[str]) -> dict[str, list[dict[str, Any]]]:
    """Per condition, every pair of benchmark rows whose success intervals are disjoint:
    ``{"higher", "lower"}`` (only those are differences; overlapping intervals tell nothing)."""
    out: dict[str, list[dict[str, Any]]] = {}
    names = list(rows)
    for cond in conditions:
        found = []
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                ca, cb = rows[a]["conditions"][cond], rows[b]["conditions"][cond]
                if ca["success_low"] > cb["success_high"]:
                    found.append({"higher": a, "lower": b})
                elif cb["success_low"] > ca["success_high"]:
                    found.append({"higher": b, "lower": a})
        out[cond] = found
    return out


def table_markdown(table: Mapping[str, Any]) -> str:
    """The walking table as markdown: the benchmark rows (success with its interval, median figures)
    with the differences the intervals show, then the ``NaoCPGResidual-v0`` rows (mean ± sd, falls with
    their interval)."""
    s = table["settings"]
    lines: list[str] = []
    if "benchmark" in table:
        b = s["benchmark"]
        head = ["controller", "condition", "success [95 % CI]", "walked/fell/div.", "forward m/cycle", "rad/step",
                "drift/m", "clearance L/R mm", "slip L/R mm/cycle", "CoT", "sat. max"]
        lines += [f"Robustness benchmark v{b['version']} conditions, {s['gait']} gait, {s['n_cycles']} cycles, "
                  f"{b['seeds']} seeds per condition (from {b['base_seed']}), same seeds for every controller; "
                  f"success with Wilson {100 * b['confidence']:g} % intervals; figures: medians.", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for name, row in table["benchmark"]["rows"].items():
            for cond, c in row["conditions"].items():
                f = c["figures"]
                lines.append("| " + " | ".join([
                    name, cond, f"{c['success']:.2f} [{c['success_low']:.2f}, {c['success_high']:.2f}]",
                    f"{c['walked']}/{c['fell']}/{c['diverged']}", f"{f['forward_per_cycle']:.3f}", f"{f['yaw_per_step']:.3f}",
                    f"{f['lateral_drift_per_metre']:.2f}", f"{f['clearance_min_mm_left']:.1f}/{f['clearance_min_mm_right']:.1f}",
                    f"{f['slip_mm_per_cycle_left']:.1f}/{f['slip_mm_per_cycle_right']:.1f}", f"{f['cost_of_transport']:.2f}",
                    f"{f['torque_saturation_max']:.3f}"]) + " |")
        lines.append("")
        for cond, found in table["benchmark"]["differences"].items():
            said = "; ".join(f"{d['higher']} > {d['lower']}" for d in found) if found else \
                "none (every pair of intervals overlaps)"
            lines.append(f"Differences in success, {cond}: {said}.")
    if "env" in table:
        e = s["env"]
        head = ["controller", "pushes", "falls [95 % CI]", "forward (m)", "survival (s)", "energy (J)", "lateral drift (m)"]
        fmt = {"forward_distance": "{:.3f}", "survival_time": "{:.1f}", "energy": "{:.0f}", "lateral_drift": "{:.3f}"}
        if lines:
            lines.append("")
        lines += [f"Residual policies and the CPG under each, also in NaoCPGResidual-v0, "
                  f"{s['gait']} gait, {s['n_cycles']} cycles, {e['episodes']} episodes (seeds {e['seed']}.."
                  f"{e['seed'] + e['episodes'] - 1}); pushes: {e['push_magnitude']:g} N for {e['push_duration']:g} s every "
                  f"{e['push_interval']:g} s, random direction. Falls with Wilson 95 % intervals; the rest mean ± sd.", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for name, row in table["env"]["rows"].items():
            for condition in CONDITIONS:
                r = row[condition]
                n = r["n_episodes"]
                k = int(round(r["falls"]["mean"] * n))
                lo, hi = r["falls_interval"]
                cells = [f"{k}/{n} [{lo:.2f}, {hi:.2f}]"] + [
                    fmt[m].format(r[m]["mean"]) + " ± " + fmt[m].format(r[m]["sd"]) for m in fmt]
                lines.append("| " + " | ".join([name, "yes" if condition == "push" else "no"] + cells) + " |")
    return "\n".join(lines) + "\n"
