"""Genome files, one module: read, resolve, write and ship.

A genome file is JSON with ``gene_names`` and ``genome`` lists (plus any provenance): the
files under ``assets/genomes/``, a fit's ``result.json`` and an RL run's ``result.json`` all
are. Values are matched to a network by gene name, so a file stays readable when the
network's gene order changes.

- :func:`read_genome` (file -> gene values of a network),
- :func:`default_genome` (the shipped best genome of a gait, else the paper's),
- :func:`resolve_genome` (``None`` / a file / values -> checked gene values),
- :func:`genome_record` and :func:`write_genome` (gene values -> file), :func:`ship_genome`
  (into the package's ``genomes/<gait>.json``, what :func:`default_genome` reads).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env._checks import real_array
from nao_cpg_env.cpg import DEFAULT_DT, CPGNetwork
from nao_cpg_env.jsonio import write_json
from nao_cpg_env.networks import paper_genome, paper_network
from nao_cpg_env.paths import asset_path

__all__ = ["read_genome", "default_genome", "resolve_genome", "genome_record", "write_genome", "ship_genome"]


def _network(network: str | CPGNetwork) -> CPGNetwork:
    return paper_network(network) if isinstance(network, str) else network


def read_genome(path: str | Path, network: str | CPGNetwork) -> NDArray[np.float64]:
    """The genome in file ``path`` for ``network`` (a gait name or a :class:`CPGNetwork`);
    ``FileNotFoundError`` / ``ValueError`` naming the file and what is wrong with it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no genome file at {path}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or "gene_names" not in data or "genome" not in data:
        raise ValueError(f"{path}: a genome file needs 'gene_names' and 'genome' lists")
    if len(data["gene_names"]) != len(data["genome"]):
        raise ValueError(f"{path}: {len(data['gene_names'])} gene names but {len(data['genome'])} values")
    return _network(network).from_dict(dict(zip(data["gene_names"], data["genome"])))


def default_genome(gait: str) -> NDArray[np.float64]:
    """The shipped best genome ``genomes/<gait>.json`` if there is one, else ``paper_genome(gait)``."""
    net = paper_network(gait)
    try:
        path = asset_path("genomes", f"{gait}.json")
    except FileNotFoundError:
        return np.clip(paper_genome(gait), net.lower, net.upper)
    return read_genome(path, gait)


def resolve_genome(genome: str | Path | ArrayLike | None, gait: str) -> NDArray[np.float64]:
    """A genome given as ``None`` (:func:`default_genome`), a genome file (:func:`read_genome`) or
    gene values, checked against the network's bounds (``ValueError`` naming the gene)."""
    if genome is None:
        g = default_genome(gait)
    elif isinstance(genome, (str, Path)):
        g = read_genome(genome, gait)
    else:
        g = real_array(genome, "genome")
    return paper_network(gait).validate(g, check_bounds=True)[0]


#: An integration whose outputs differ from the converged one by more than this (or that diverges
#: where the converged one does not, or the other way round) is flagged in the genome's record.
INTEGRATION_TOLERANCE: float = 0.01


def integration_record(net: CPGNetwork, genome: ArrayLike, dt: float = DEFAULT_DT, substeps: Any = "auto") -> dict[str, Any]:
    """How the genome's CPG is integrated (to reproduce it elsewhere, e.g. on the robot), and how far
    that integration is from the converged one (:mod:`nao_cpg_env.cpg.accuracy`: largest per-joint
    relative error over 10-60 s; ``None`` where either diverges). ``trusted`` is False where the
    error exceeds :data:`INTEGRATION_TOLERANCE` or only one of the two diverges: an optimizer can
    find a genome whose rhythm is an integration error (docs/fit.md)."""
    from nao_cpg_env.cpg import MAX_STEP, MAX_STEP_PER_TAU, accuracy

    g = np.asarray(genome, dtype=float)[None, :]
    n_sub = int(net.substeps(g, dt, substeps, check_bounds=False)[0])
    times = net.times(accuracy.DURATION, dt)
    y, div = net.simulate(g, accuracy.DURATION, dt=dt, substeps=n_sub, return_status=True, check_bounds=False)
    y_ref, div_ref = net.simulate(g, accuracy.DURATION, dt=dt, substeps=max(accuracy.REFERENCE_SUBSTEPS, n_sub),
                                  return_status=True, check_bounds=False)
    error = None if (div[0] or div_ref[0]) else float(accuracy.output_error(y, y_ref, times)[0])
    trusted = bool(div[0] == div_ref[0] and (error is None or error <= INTEGRATION_TOLERANCE))
    return {"method": "Heun", "output_dt": float(dt), "substeps": n_sub, "step": float(dt) / n_sub,
            "rule": str(substeps), "max_step": MAX_STEP, "max_step_per_tau": MAX_STEP_PER_TAU,
            "error_vs_converged": error, "diverges": bool(div[0]), "diverges_converged": bool(div_ref[0]),
            "trusted": trusted}


def genome_record(net: CPGNetwork, genome: ArrayLike, **extra: Any) -> dict[str, Any]:
    """The JSON form of a genome file: topology, gene names, values, then ``extra`` (provenance),
    the ``integration`` (unless given) and, when ``gait`` is given and no ``fit`` is, both fit
    objectives against that gait's shipped reference (:func:`nao_cpg_env.fit.fit_record`)."""
    record = {"topology": net.topology.name, "gene_names": list(net.gene_names),
              "genome": [float(v) for v in np.asarray(genome, dtype=float)], **extra}
    record.setdefault("integration", integration_record(net, genome))
    if "fit" not in record and extra.get("gait"):
        from nao_cpg_env.fit import fit_record, load_periodic_reference

        record["fit"] = fit_record(net, genome, load_periodic_reference(str(extra["gait"])))
    return record


def write_genome(path: str | Path, record: dict[str, Any]) -> Path:
    """Write a :func:`genome_record` to ``path`` (folders made); returns the path."""
    path = Path(path)
    write_json(path, record)
    return path


def ship_genome(gait: str, record: dict[str, Any]) -> Path:
    """Make ``record`` the gait's shipped genome (``genomes/<gait>.json`` in the package data,
    what :func:`default_genome` and the envs read); returns the path written."""
    paper_network(gait)  # a known gait
    return write_genome(asset_path("genomes") / f"{gait}.json", record)
