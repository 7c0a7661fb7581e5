"""Controller files: a genome plus its feedback kinds and gains, as one versioned JSON.

A controller file says everything a simulator or the robot needs to build the controller::

    {
      "format": "nao-cpg controller", "version": 1, "gait": "straight",
      "genome_file": "straight.json", "genome_sha256": "<sha256 of that file's bytes>",
      "feedback": {"kinds": ["attitude", "phase_reset", "load"],
                   "gains": {"k_roll": 0.4, "k_roll_rate": 0.05, ...}},
      "control_period": 0.01,
      "provenance": {...}
    }

The genome is either named (``genome_file``, relative to the controller file's folder, else to
the package's ``assets/`` folder, with the SHA-256 of the file it was tuned on) or given inline
(``gene_names`` and ``genome`` lists, as in a genome file). The gains are named: a gain missing or
not known for the kinds (a wrong gain count), a genome file whose hash differs, or a file of another
gait than the one asked for is a ``ValueError`` naming it. A plain genome file (``assets/genomes/*.json``,
an optimizer's ``result.json``) reads as the open-loop controller (no feedback kinds).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.controllers import CONTROL_PERIOD_V5, FeedbackCPG, OpenLoopCPG, check_gains, check_kinds, gain_layout
from nao_cpg_env.genomes import read_genome
from nao_cpg_env.jsonio import write_json
from nao_cpg_env.paper import GAITS
from nao_cpg_env.paths import asset_path

#: The ``format`` field of a controller file, and the version this code reads and writes.
CONTROLLER_FORMAT: str = "nao-cpg controller"
CONTROLLER_FILE_VERSION: int = 1


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass(frozen=True)
class ControllerSpec:
    """What a controller file holds: ``gait``, ``genome (n_genes,)``, feedback ``kinds`` (empty: open
    loop) with ``gains (n_gains,)`` in :func:`~nao_cpg_env.controllers.gain_layout` order, the
    ``control_period`` (s), and where the genome came from."""

    gait: str
    genome: NDArray[np.float64]
    kinds: tuple[str, ...] = ()
    gains: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    control_period: float = CONTROL_PERIOD_V5
    genome_file: str | None = None
    genome_sha256: str | None = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.gait not in GAITS:
            raise ValueError(f"unknown gait {self.gait!r} (known: {', '.join(GAITS)})")
        kinds = check_kinds(self.kinds) if self.kinds else ()
        object.__setattr__(self, "kinds", kinds)
        names, bounds = gain_layout(kinds) if kinds else ((), ())
        gains = check_gains(self.gains, 1, names, bounds)[0] if kinds else np.zeros(0)
        object.__setattr__(self, "gains", gains)
        if not (np.isfinite(self.control_period) and self.control_period > 0):
            raise ValueError(f"control_period must be a positive number of seconds, got {self.control_period!r}")

    @property
    def gain_names(self) -> tuple[str, ...]:
        return gain_layout(self.kinds)[0] if self.kinds else ()

    @property
    def closed_loop(self) -> bool:
        return bool(self.kinds)

    def make(self, genomes: ArrayLike | None = None, gains: ArrayLike | None = None, **kwargs):
        """The controller: :class:`~nao_cpg_env.controllers.FeedbackCPG` of the kinds (or
        :class:`~nao_cpg_env.controllers.OpenLoopCPG` without any), for ``genomes`` / ``gains`` rows
        (default: the file's, one row); ``kwargs`` go to the controller (``cpg_dt``, ``cpg_warmup``)."""
        genomes = self.genome if genomes is None else genomes
        kwargs.setdefault("control_period", self.control_period)
        if not self.kinds:
            return OpenLoopCPG(genomes, self.gait, **kwargs)
        return FeedbackCPG(genomes, self.gains if gains is None else gains, self.gait, kinds=self.kinds, **kwargs)


def _resolve_genome_file(ref: str, folder: Path) -> Path:
    local = folder / ref
    if local.is_file():
        return local
    try:
        return asset_path(*Path(ref).parts)
    except FileNotFoundError:
        raise FileNotFoundError(f"genome file {ref!r} not found next to the controller file ({folder}) "
                                "nor under the package's assets/") from None


def read_controller(path: str | Path, gait: str | None = None) -> ControllerSpec:
    """The :class:`ControllerSpec` in ``path`` (a controller file, or a genome file: open loop).
    ``gait``: the gait asked for (a file of another is an error); ``FileNotFoundError`` / ``ValueError``
    naming the file and what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no controller file at {path}")
    if path.suffix == ".zip":
        raise ValueError(f"{path}: a residual policy, not a controller file (a genome with feedback gains)")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a controller or genome JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a controller or genome JSON (an object is expected)")
    is_controller = data.get("format") == CONTROLLER_FORMAT or "feedback" in data
    if not is_controller and not ("gene_names" in data and "genome" in data):
        raise ValueError(f"{path}: neither a controller file (format {CONTROLLER_FORMAT!r}) nor a genome file "
                         "('gene_names' and 'genome' lists)")
    if is_controller and data.get("version") != CONTROLLER_FILE_VERSION:
        raise ValueError(f"{path}: controller file version {data.get('version')!r}; this code reads version "
                         f"{CONTROLLER_FILE_VERSION}")
    file_gait = data.get("gait", data.get("topology"))
    if file_gait is not None and file_gait not in GAITS:
        raise ValueError(f"{path}: unknown gait {file_gait!r} (known: {', '.join(GAITS)})")
    if gait is not None and gait not in GAITS:
        raise ValueError(f"unknown gait {gait!r} (known: {', '.join(GAITS)})")
    if gait is not None and file_gait is not None and gait != file_gait:
        raise ValueError(f"{path} is a {file_gait!r} controller, not a {gait!r} one")
    gait = gait or file_gait
    if gait is None:
        raise ValueError(f"{path} does not say its gait; give it ({' or '.join(GAITS)})")
    genome_file = sha = None
    if is_controller and "genome_file" in data:
        genome_file, sha = str(data["genome_file"]), data.get("genome_sha256")
        source = _resolve_genome_file(genome_file, path.parent)
        if sha is not None and file_sha256(source) != sha:
            raise ValueError(f"{path}: genome file {source} has changed since the gains were made for it "
                             f"(SHA-256 {file_sha256(source)[:12]}..., the controller file says {str(sha)[:12]}...)")
        genome_data = json.loads(source.read_text())
        genome_gait = genome_data.get("gait", genome_data.get("topology"))
        if genome_gait is not None and genome_gait != gait:
            raise ValueError(f"{path}: its genome file {source} is a {genome_gait!r} genome, the controller a {gait!r} one")
    else:
        source = path
    try:
        genome = read_genome(source, gait)
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{source}: not a {gait!r} genome ({exc})") from None
    if not is_controller:
        return ControllerSpec(gait, genome)
    kinds, gains = read_feedback(data.get("feedback") or {}, str(path))
    try:
        return ControllerSpec(gait, genome, kinds, gains,
                              float(data.get("control_period", CONTROL_PERIOD_V5)), genome_file, sha,
                              dict(data.get("provenance") or {}))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None


def read_feedback(feedback: Any, where: str) -> tuple[tuple[str, ...], NDArray[np.float64]]:
    """The kinds and gains (in :func:`~nao_cpg_env.controllers.gain_layout` order) of a controller file's
    ``feedback`` block, ``{"kinds": [...], "gains": {name: value}}``; ``ValueError`` starting with ``where``
    and naming a missing, unknown or bad gain."""
    kinds = tuple(feedback.get("kinds") or ()) if isinstance(feedback, dict) else ()
    if not kinds:
        raise ValueError(f"{where}: 'feedback' needs a list of 'kinds' and their 'gains' by name")
    try:
        names, bounds = gain_layout(kinds)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    given = feedback.get("gains")
    if not isinstance(given, dict):
        raise ValueError(f"{where}: feedback 'gains' must map each gain's name to its value")
    missing, unknown = [n for n in names if n not in given], sorted(set(given) - set(names))
    if missing or unknown:
        raise ValueError(f"{where}: {len(given)} gains for the kinds {list(kinds)}, which take {len(names)} "
                         f"({', '.join(names)}); missing {missing}, unknown {unknown}")
    try:
        gains = check_gains(np.array([float(given[n]) for n in names]), 1, names, bounds)[0]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None
    return check_kinds(kinds), gains


def feedback_block(spec: Any) -> dict[str, Any]:
    """A controller's ``feedback`` block, the inverse of :func:`read_feedback` (``spec``: anything with
    ``kinds``, ``gain_names`` and ``gains``, a :class:`ControllerSpec` or a residual policy's spec)."""
    return {"kinds": list(spec.kinds), "gains": dict(zip(spec.gain_names, map(float, spec.gains)))}


def controller_record(spec: ControllerSpec, genome_file: str | Path | None = None, relative_to: str | Path | None = None
                      ) -> dict[str, Any]:
    """The JSON object of ``spec``: the genome by ``genome_file`` (written relative to ``relative_to``, the
    controller file's folder, when it is below it, else to the package's assets/ when it is there; with
    its SHA-256) or inline."""
    from nao_cpg_env.networks import paper_network

    out: dict[str, Any] = {"format": CONTROLLER_FORMAT, "version": CONTROLLER_FILE_VERSION, "gait": spec.gait}
    if genome_file is not None:
        gf = Path(genome_file)
        ref = str(gf.resolve())
        assets = asset_path("genomes").parent.resolve()
        for root in ([Path(relative_to).resolve()] if relative_to is not None else []) + [assets]:
            try:  # next to the controller file, else under the package's assets/
                ref = gf.resolve().relative_to(root).as_posix()
                break
            except ValueError:
                continue
        out["genome_file"], out["genome_sha256"] = ref, file_sha256(gf)
    else:
        net = paper_network(spec.gait)
        out["gene_names"], out["genome"] = list(net.gene_names), [float(v) for v in spec.genome]
    out["feedback"] = feedback_block(spec)
    out["control_period"] = spec.control_period
    if spec.provenance:
        out["provenance"] = spec.provenance
    return out


def write_controller(path: str | Path, spec: ControllerSpec, genome_file: str | Path | None = None) -> Path:
    """Write ``spec`` to ``path`` (see :func:`controller_record`); returns the path."""
    path = Path(path)
    write_json(path, controller_record(spec, genome_file, relative_to=path.parent))
    return path
