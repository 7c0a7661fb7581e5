"""``CPGNetwork``: genome -> named parameters -> oscillator outputs, batched and online."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nao_cpg_env.cpg import kernel
from nao_cpg_env.cpg.topology import (
    INTERNAL_PARAMS, Gene, Topology, gene_layout,
)

#: |x| or |v| of any neuron above this counts as divergence. With the gene bounds a
#: non-diverging network stays within |x| <~ r + sum |W| y, i.e. tens; 1e4 would mean
#: joint targets of thousands of radians.
DIVERGENCE_BOUND: float = 1e4
#: Default integration step, seconds (the GA's 100 Hz grid, = the reference gaits' sampling).
DEFAULT_DT: float = 0.01
#: Largest Heun step of the default integration, seconds (16 steps per 10 ms output step), and
#: the largest as a fraction of a genome's smallest ``tau1`` (binding below tau1 = 0.1 s: 32
#: steps per 10 ms at the bound 0.05 s). Chosen from the accuracy study in docs/cpg.md
#: ("Integration accuracy"): the steps that keep the outputs within 1 % of the converged ODE
#: solution. Outputs stay on the ``dt`` grid.
MAX_STEP: float = 0.01 / 16
MAX_STEP_PER_TAU: float = 0.00625
#: Most substeps the default integration takes per output step; a genome that would need more
#: (time constants far below the bounds, or a coarse ``dt``) is an error, never a silently
#: coarse integration.
MAX_SUBSTEPS: int = 256
#: Initial membrane state kick: extensor of left-side oscillators, flexor of right-side ones.
INITIAL_KICK: float = 0.1
#: How many ``CPGParams`` objects :meth:`CPGNetwork.step` keeps its kernel arrays for.
_STEP_ARGS_CACHE_SIZE: int = 4

Array = NDArray[np.float64]


def substeps_for(tau1: ArrayLike, tau2: ArrayLike, dt: float = DEFAULT_DT) -> NDArray[np.intp]:
    """Heun substeps per output step ``dt`` of each row of ``tau1``, ``tau2`` ``(P, n_oscillators)``:
    ``ceil(dt / min(MAX_STEP, MAX_STEP_PER_TAU * min tau1))``; ``ValueError`` naming the rows
    beyond ``MAX_SUBSTEPS``. (``tau2`` sets no bound: the accuracy study finds the error does
    not follow it; it is accepted so that callers pass both time constants.)"""
    del tau2
    tau_min = np.min(np.atleast_2d(tau1), axis=1)
    step = np.minimum(MAX_STEP, MAX_STEP_PER_TAU * tau_min)
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.ceil(dt / step - 1e-9)
    over = np.flatnonzero(~(need <= MAX_SUBSTEPS))
    if over.size:
        row = int(over[0])
        raise ValueError(
            f"row(s) {over[:10].tolist()} would need {need[row]:g} Heun substeps per dt = {dt:g} s (smallest time "
            f"constant {tau_min[row]:g} s; cap MAX_SUBSTEPS = {MAX_SUBSTEPS}): raise the time constants or lower dt"
        )
    return np.maximum(need, 1).astype(np.intp)


def _resolve_substeps(substeps, params: "CPGParams", dt: float) -> NDArray[np.intp]:
    """``substeps`` of a call as ``(P,)`` ints: ``"auto"`` -> :func:`substeps_for`, an int >= 1 -> that
    (an explicit count is the caller's choice and is not capped)."""
    n_pop = params.r.shape[0]
    if isinstance(substeps, str):
        if substeps != "auto":
            raise ValueError(f"substeps must be 'auto' or an int >= 1, got {substeps!r}")
        return substeps_for(params.tau1, params.tau2, dt)
    value = int(substeps) if np.ndim(substeps) == 0 else None
    if value is None or value != substeps or value < 1:
        raise ValueError(f"substeps must be 'auto' or an int >= 1, got {substeps!r}")
    return np.full(n_pop, value, dtype=np.intp)


class CPGDivergenceError(ValueError):
    """Raised when a simulated row leaves ``|state| <= DIVERGENCE_BOUND`` or becomes non-finite."""

    def __init__(self, rows: NDArray[np.intp]):
        self.rows = np.asarray(rows)
        shown = self.rows[:20].tolist()
        more = f" (+{self.rows.size - 20} more)" if self.rows.size > 20 else ""
        super().__init__(
            f"CPG simulation diverged (non-finite or |state| > {DIVERGENCE_BOUND:g}) for population "
            f"index(es) {shown}{more}; pass return_status=True to get NaN rows and flags instead"
        )


@dataclass(frozen=True)
class CPGState:
    """Membrane potentials ``x`` and adaptation ``v`` of every neuron, each ``(P, n_neurons)`` (16 in the paper)."""

    x: Array
    v: Array


@dataclass(frozen=True)
class CPGParams:
    """Decoded parameters (paper network: 8 oscillators, 16 neurons). ``tau1, tau2, beta, c1, c2``:
    ``(P, 8)`` per oscillator; ``r``: ``(P, 16)`` per neuron; ``W``: ``(P, 16, 16)`` with ``W[p, i, j]`` = inhibition of
    neuron ``i`` by neuron ``j`` (zero where the topology has no connection)."""

    tau1: Array
    tau2: Array
    beta: Array
    c1: Array
    c2: Array
    r: Array
    W: Array


class CPGNetwork:
    """A Matsuoka CPG network built from a :class:`~nao_cpg_env.cpg.topology.Topology`.

    Genomes are float arrays ``(n_genes,)`` or ``(P, n_genes)`` in :attr:`gene_names` order.
    Outputs are sampled every ``dt``: :meth:`times` is ``dt, 2 dt, ..., T dt`` (t = 0 is *not*
    included), ``T = duration / dt``. Each output step is ``substeps`` Heun steps of
    ``dt / substeps``; the default ``"auto"`` picks them per genome (:func:`substeps_for`).
    """

    def __init__(self, topology: Topology):
        self.topology = topology
        self.joint_names: tuple[str, ...] = topology.joints
        self.oscillator_names: tuple[str, ...] = topology.oscillators
        self.neuron_names: tuple[str, ...] = topology.neurons
        self.n_stages: int = len(topology.stages)
        self._layout = gene_layout(topology)
        self.genes: tuple[Gene, ...] = self._layout.genes
        self.gene_names: tuple[str, ...] = tuple(g.name for g in self.genes)
        self.gene_kinds: tuple[str, ...] = tuple(g.kind for g in self.genes)
        self.lower: Array = np.array([g.lower for g in self.genes])
        self.upper: Array = np.array([g.upper for g in self.genes])
        self.n_genes: int = len(self.genes)
        self._index = {name: i for i, name in enumerate(self.gene_names)}
        conns = self._layout.connections
        self._conn_target, self._conn_source = conns[:, 0], conns[:, 1]
        self._csr_cache: dict[tuple, tuple[NDArray[np.intp], ...]] = {}
        self._step_args_cache: list[tuple[CPGParams, dict, dict]] = []  # most recent first, see _step_args
        assert len(set(self.gene_names)) == self.n_genes
        for a in (self.lower, self.upper):
            a.setflags(write=False)

    def __repr__(self) -> str:
        return f"CPGNetwork({self.topology.name!r}, n_genes={self.n_genes}, count={self.count()})"

    # ----------------------------------------------------------------- layout
    def count(self) -> dict[str, int]:
        """Number of genes per kind: ``{"internal", "external", "inhibition"}``."""
        return {k: self.gene_kinds.count(k) for k in ("internal", "external", "inhibition")}

    def stage_genes(self, k: int) -> tuple[int, ...]:
        """Indices of the genes GA stage ``k`` (paper: 1..5) optimizes; the stages partition all genes."""
        self._check_stage(k)
        return tuple(i for i, g in enumerate(self.genes) if g.stage == k)

    def stage_joints(self, k: int) -> tuple[int, ...]:
        """Indices into :attr:`joint_names` of the joints stage ``k`` fits."""
        self._check_stage(k)
        return tuple(sorted(self.oscillator_names.index(o) for o in self.topology.stages[k - 1]))

    def _check_stage(self, k: int) -> None:
        if k not in range(1, self.n_stages + 1):
            raise ValueError(f"stage must be one of 1..{self.n_stages}, got {k!r}")

    def times(self, duration: float, dt: float = DEFAULT_DT) -> Array:
        """Sample times of :meth:`simulate`'s T axis: ``dt * (1 .. T)``."""
        return dt * np.arange(1, self._n_steps(duration, dt) + 1)

    @staticmethod
    def _n_steps(duration: float, dt: float) -> int:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive finite number, got {duration!r}")
        n = int(round(duration / dt))
        if n < 1 or abs(n * dt - duration) > 1e-9 * max(1.0, duration):
            raise ValueError(f"duration {duration!r} is not a whole number of steps dt={dt!r}")
        return n

    # ------------------------------------------------------------- validation
    def validate(self, genomes: ArrayLike, check_bounds: bool = True) -> Array:
        """Return genomes as a float ``(P, n_genes)`` array; ``ValueError`` naming bad genes.

        Checks the length, finiteness (always) and the bounds ``lower <= g <= upper``
        (unless ``check_bounds=False``).
        """
        raw = np.asarray(genomes)
        if np.iscomplexobj(raw):  # numpy would keep the real part with only a warning
            bad = np.flatnonzero(np.imag(raw).reshape(-1) != 0)
            i = int(bad[0]) if bad.size else 0
            raise ValueError(f"genomes must be real numbers; gene {self.gene_names[i % self.n_genes]!r} "
                             f"is complex ({complex(raw.reshape(-1)[i])})")
        g = np.array(raw, dtype=float, copy=True)
        if g.ndim == 1:
            g = g[None, :]
        if g.ndim != 2 or g.shape[1] != self.n_genes:
            raise ValueError(
                f"{self.topology.name!r} genomes must have shape ({self.n_genes},) or (P, {self.n_genes}); "
                f"got {np.shape(genomes)}"
            )
        bad = ~np.isfinite(g)
        if bad.any():
            raise ValueError(f"non-finite gene value(s): {self._describe(g, bad)}")
        if check_bounds:
            bad = (g < self.lower) | (g > self.upper)
            if bad.any():
                raise ValueError(f"gene value(s) outside bounds: {self._describe(g, bad, with_bounds=True)}")
        return g

    def _describe(self, g: Array, bad: NDArray[np.bool_], with_bounds: bool = False) -> str:
        parts = []
        for j in np.flatnonzero(bad.any(axis=0))[:10]:
            rows = np.flatnonzero(bad[:, j])
            item = f"{self.gene_names[j]!r} (gene {j}) = {float(g[rows[0], j])!r}"
            if with_bounds:
                item += f" not in [{self.lower[j]:g}, {self.upper[j]:g}]"
            item += f" in individual(s) {rows[:5].tolist()}{'...' if rows.size > 5 else ''}"
            parts.append(item)
        n_bad = int(bad.any(axis=0).sum())
        return "; ".join(parts) + (f"; and {n_bad - 10} more genes" if n_bad > 10 else "")

    # ---------------------------------------------------------- named access
    def to_dict(self, genome: ArrayLike) -> dict[str, float]:
        """One genome as ``{gene name: value}``."""
        g = self.validate(genome, check_bounds=False)
        if g.shape[0] != 1:
            raise ValueError(f"to_dict takes one genome of shape ({self.n_genes},), got {np.shape(genome)}")
        return dict(zip(self.gene_names, g[0].tolist()))

    def from_dict(self, values: Mapping[str, float]) -> Array:
        """Genome ``(n_genes,)`` from ``{gene name: value}``; unknown or missing names raise ``ValueError``."""
        unknown = sorted(set(values) - set(self._index))
        missing = [n for n in self.gene_names if n not in values]
        if unknown or missing:
            raise ValueError(f"{self.topology.name!r} genome dict: unknown gene name(s) {unknown}, missing {missing}")
        return self.validate([float(values[n]) for n in self.gene_names], check_bounds=False)[0]

    def gene_index(self, name: str) -> int:
        """Index of the gene called ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise ValueError(f"no gene named {name!r} in the {self.topology.name!r} network") from None

    # ---------------------------------------------------------------- decode
    def decode(self, genomes: ArrayLike, check_bounds: bool = True) -> CPGParams:
        """Named parameter arrays of ``genomes`` (validated)."""
        g = self.validate(genomes, check_bounds)
        lay = self._layout
        W = np.zeros((g.shape[0], len(self.neuron_names), len(self.neuron_names)))
        W[:, self._conn_target, self._conn_source] = g[:, lay.connection_gene]
        internal = {p: g[:, lay.internal_index[p]] for p in INTERNAL_PARAMS}
        return CPGParams(r=g[:, lay.input_index], W=W, **internal)

    def _csr(self, neurons: NDArray[np.intp], drive_neurons: NDArray[np.intp]):
        """CSR source lists for integrating ``neurons`` with ``drive_neurons`` fed in (cached)."""
        key = (tuple(neurons.tolist()), tuple(drive_neurons.tolist()))
        if key not in self._csr_cache:
            local = {int(n): i for i, n in enumerate(neurons)}
            local.update({int(n): len(neurons) + d for d, n in enumerate(drive_neurons)})
            indptr, indices, pairs = [0], [], []
            for n in neurons:
                for src in self._conn_source[self._conn_target == n]:  # global source order: same sum order
                    if int(src) not in local:
                        raise ValueError(
                            f"neuron {self.neuron_names[n]} depends on {self.neuron_names[src]}, "
                            "which is neither simulated nor driven"
                        )
                    indices.append(local[int(src)])
                    pairs.append((n, src))
                indptr.append(len(indices))
            pairs_a = np.array(pairs, dtype=np.intp).reshape(-1, 2)
            self._csr_cache[key] = (np.array(indptr, dtype=np.intp), np.array(indices, dtype=np.intp),
                                    pairs_a[:, 0].copy(), pairs_a[:, 1].copy())
        return self._csr_cache[key]

    def _kernel_args(self, params: CPGParams, neurons: NDArray[np.intp], oscillators: NDArray[np.intp],
                     drive_neurons: NDArray[np.intp] = np.zeros(0, dtype=np.intp)):
        """Per-neuron arrays and CSR sources for integrating ``neurons`` (others: driven or absent)."""
        indptr, indices, tgt, src = self._csr(np.asarray(neurons), np.asarray(drive_neurons))
        osc_of = neurons // 2
        return dict(
            inv_tau1=1.0 / params.tau1[:, osc_of], inv_tau2=1.0 / params.tau2[:, osc_of], beta=params.beta[:, osc_of],
            r=params.r[:, neurons], w=params.W[:, tgt, src], indptr=indptr, indices=indices,
            c1=params.c1[:, oscillators], c2=params.c2[:, oscillators],
        )

    def _step_args(self, params: CPGParams) -> dict:
        """:meth:`_kernel_args` of the whole network for ``params``, cached per ``CPGParams`` object.

        ``CPGParams`` is frozen; its arrays are treated as read-only once stepped with. The
        last few objects are kept (identity, not equality), so an episode stepping one
        ``params`` builds the arrays once.
        """
        return self._step_cache(params)[0]

    def _step_substeps(self, params: CPGParams, dt: float) -> NDArray[np.intp]:
        """``substeps="auto"`` of ``params`` at ``dt`` (:func:`substeps_for`), cached as :meth:`_step_args`."""
        per_dt = self._step_cache(params)[1]
        if dt not in per_dt:
            per_dt[dt] = _resolve_substeps("auto", params, dt)
        return per_dt[dt]

    def _step_plan(self, params: CPGParams, dt: float, parallel: bool | None) -> kernel.LanesPlan:
        """The kernel's :func:`~nao_cpg_env.cpg.kernel.lanes_plan` of ``params`` at ``dt``, cached as :meth:`_step_args`."""
        per_dt = self._step_cache(params)[1]
        key = ("plan", dt, parallel)
        if key not in per_dt:
            args = self._step_args(params)
            per_dt[key] = kernel.lanes_plan(self._step_substeps(params, dt), args["indptr"], args["indices"],
                                            len(self.neuron_names), 0, parallel)
        return per_dt[key]

    def _step_cache(self, params: CPGParams) -> tuple[dict, dict]:
        for i, (cached, args, per_dt) in enumerate(self._step_args_cache):
            if cached is params:
                if i:
                    self._step_args_cache.insert(0, self._step_args_cache.pop(i))
                return args, per_dt
        every = np.arange(len(self.neuron_names), dtype=np.intp)
        args = self._kernel_args(params, every, np.arange(len(self.oscillator_names), dtype=np.intp))
        per_dt: dict = {}
        self._step_args_cache.insert(0, (params, args, per_dt))
        del self._step_args_cache[_STEP_ARGS_CACHE_SIZE:]
        return args, per_dt

    # ------------------------------------------------------------- simulate
    def initial_state(self, n_population: int = 1, noise: float = 0.0, seed: int | None = None) -> CPGState:
        """Deterministic start: ``v = 0``; ``x = 0`` except ``x = INITIAL_KICK`` (0.1) on the flexor of
        every right-side (``r...``) oscillator and the extensor of every other one (legs start in anti-phase).
        ``noise > 0`` adds ``noise * N(0, 1)`` to ``x`` from ``numpy.random.default_rng(seed)``."""
        if int(n_population) < 1:
            raise ValueError(f"n_population must be >= 1, got {n_population!r}")
        x = np.zeros((int(n_population), len(self.neuron_names)))
        for k, osc in enumerate(self.oscillator_names):
            x[:, 2 * k + (1 if osc.startswith("r") else 0)] = INITIAL_KICK
        if noise:
            x = x + noise * np.random.default_rng(seed).standard_normal(x.shape)
        return CPGState(x=x, v=np.zeros_like(x))

    def _state_for(self, initial_state: CPGState | None, n_pop: int) -> CPGState:
        if initial_state is None:
            return self.initial_state(n_pop)
        if not isinstance(initial_state, CPGState):
            raise ValueError(f"state must be a CPGState (see initial_state), got {type(initial_state).__name__}")
        shape = (n_pop, len(self.neuron_names))
        x, v = np.asarray(initial_state.x, float), np.asarray(initial_state.v, float)
        if x.shape != shape or v.shape != shape:
            raise ValueError(f"initial_state x and v must have shape {shape}, got {x.shape} and {v.shape}")
        if not (np.isfinite(x).all() and np.isfinite(v).all()):
            raise ValueError("state x or v contains non-finite values (a diverged row cannot be stepped on)")
        return CPGState(x, v)

    @staticmethod
    def _finish(out: Array, diverged: NDArray[np.bool_], return_status: bool):
        out[diverged] = np.nan
        if return_status:
            return out, diverged
        if diverged.any():
            raise CPGDivergenceError(np.flatnonzero(diverged))
        return out

    def substeps(self, genomes: ArrayLike, dt: float = DEFAULT_DT, substeps="auto", check_bounds: bool = True) -> NDArray[np.intp]:
        """Heun substeps per output step that :meth:`simulate` uses for each genome, ``(P,)``."""
        return _resolve_substeps(substeps, self.decode(genomes, check_bounds), dt)

    def simulate(self, genomes: ArrayLike, duration: float, dt: float = DEFAULT_DT, return_status: bool = False,
                 check_bounds: bool = True, initial_state: CPGState | None = None, return_state: bool = False,
                 substeps="auto"):
        """Oscillator outputs ``c1 y_e - c2 y_f`` of every joint, ``(P, T, 8)``, at :meth:`times`.

        Accepts ``(n_genes,)`` or ``(P, n_genes)`` genomes. ``substeps``: Heun steps per output
        step, ``"auto"`` (per genome, :func:`substeps_for`) or an int. A row that diverges is NaN;
        ``return_status=True`` returns ``(outputs, diverged (P,) bool)``, otherwise any
        divergence raises :class:`CPGDivergenceError` naming the rows. ``return_state=True``
        appends the state after the last step (NaN rows where diverged), to continue from.
        """
        n_steps = self._n_steps(duration, dt)
        params = self.decode(genomes, check_bounds)
        n_pop = params.r.shape[0]
        state = self._state_for(initial_state, n_pop)
        every = np.arange(len(self.neuron_names), dtype=np.intp)
        args = self._kernel_args(params, every, np.arange(len(self.oscillator_names), dtype=np.intp))
        n_sub = _resolve_substeps(substeps, params, dt)
        out, x, v, diverged, _ = kernel.integrate(
            state.x, state.v, drive=np.zeros((n_steps, 2, 0)), dt=dt, n_steps=n_steps, bound=DIVERGENCE_BOUND,
            substeps=n_sub, **args
        )
        result = self._finish(out, diverged, return_status)
        if not return_state:
            return result
        x[diverged] = np.nan
        v[diverged] = np.nan
        return (*result, CPGState(x, v)) if return_status else (result, CPGState(x, v))

    def step(self, state: CPGState, params: CPGParams, dt: float = DEFAULT_DT, extra_input: ArrayLike | None = None,
             return_status: bool = False, substeps="auto"):
        """One output step ``dt`` of the online form: ``(state, params) -> (new state, y (P, 8))``,
        ``substeps`` Heun steps as in :meth:`simulate` (the same outputs, step after step).

        ``extra_input`` (``(P, n_neurons)``, optional) is added to ``r`` for this step (sensory feedback).
        ``state`` is not modified. Divergence is reported as in :meth:`simulate`
        (``return_status=True`` returns ``(state, y, diverged)``).
        """
        result = self.steps(state, params, 1, dt, extra_input, return_status, substeps)
        return (result[0], result[1][:, 0], *result[2:])

    def online_step(self, params: CPGParams, dt: float = DEFAULT_DT) -> "OnlineStep":
        """:meth:`step` of ``params`` at ``dt`` (``substeps="auto"``, one thread) with its kernel arrays made
        once, for a controller that steps the same population every tick (:class:`OnlineStep`)."""
        if not isinstance(params, CPGParams):
            raise ValueError(f"params must be a CPGParams (see decode), got {type(params).__name__}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        return OnlineStep(kernel.PreparedStep(self._step_args(params), self._step_plan(params, dt, False), dt,
                                              DIVERGENCE_BOUND))

    def steps(self, state: CPGState, params: CPGParams, n_steps: int, dt: float = DEFAULT_DT,
              extra_input: ArrayLike | None = None, return_status: bool = False, substeps="auto"):
        """:meth:`step` ``n_steps`` times in one integration: ``(new state, y (P, n_steps, 8))`` (the same
        outputs; ``extra_input`` held over all of them), with the kernel arrays of ``params`` cached."""
        if int(n_steps) != n_steps or n_steps < 1:
            raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        if not isinstance(params, CPGParams):
            raise ValueError(f"params must be a CPGParams (see decode), got {type(params).__name__}")
        n_pop = params.r.shape[0]
        state = self._state_for(state, n_pop)
        if extra_input is not None:
            extra = np.asarray(extra_input, dtype=float)
            shape = (n_pop, len(self.neuron_names))
            if extra.shape != shape or not np.isfinite(extra).all():
                raise ValueError(f"extra_input must be finite with shape {shape}, got {extra.shape}")
        args = self._step_args(params)
        if extra_input is not None:
            args = {**args, "r": params.r + extra}  # = (r + extra)[:, every neuron]
        parallel = False if n_steps == 1 else None
        if isinstance(substeps, str) and substeps == "auto":
            n_sub, plan = self._step_substeps(params, dt), self._step_plan(params, dt, parallel)
        else:
            n_sub, plan = _resolve_substeps(substeps, params, dt), None
        out, x, v, diverged, _ = kernel.integrate(
            state.x, state.v, drive=np.zeros((int(n_steps), 2, 0)), dt=dt, n_steps=int(n_steps), bound=DIVERGENCE_BOUND,
            parallel=parallel, substeps=n_sub, plan=plan, **args
        )
        y = out
        if diverged.any():
            x[diverged] = np.nan
            v[diverged] = np.nan
        new_state = CPGState(x, v)
        if return_status:
            return new_state, y, diverged
        if diverged.any():
            raise CPGDivergenceError(np.flatnonzero(diverged))
        return new_state, y

    # -------------------------------------------------------- stage-wise
    def stage_simulator(self, k: int, base_genome: ArrayLike, duration: float, dt: float = DEFAULT_DT,
                        check_bounds: bool = True, substeps="auto") -> Callable:
        """``f(values, return_status=False)`` -> outputs ``(P, T, len(stage_joints(k)))`` of stage ``k``'s joints
        for ``base_genome`` with the genes :meth:`stage_genes` ``(k)`` replaced by ``values (P, n_stage_genes)``.

        Only stage ``k``'s oscillators are integrated; the neurons they listen to (the hip
        pitches) are simulated once from ``base_genome`` and fed in at both Heun substeps,
        which is exact because nothing feeds back into them (one-way coupling). Each genome
        is integrated at its own substeps (as :meth:`simulate` would); the hip pitches are
        simulated once per substep count in use. Raises ``ValueError`` for a topology where
        stage ``k`` is not one-way coupled.
        """
        n_steps = self._n_steps(duration, dt)
        base = self.validate(base_genome, check_bounds)
        if base.shape[0] != 1:
            raise ValueError(f"base_genome must be one genome of shape ({self.n_genes},), got {np.shape(base_genome)}")
        genes = np.array(self.stage_genes(k), dtype=np.intp)
        oscillators = np.array(self.stage_joints(k), dtype=np.intp)
        neurons = np.sort(np.concatenate([2 * oscillators, 2 * oscillators + 1]))
        inside = np.isin(self._conn_target, neurons)
        upstream = np.unique(self._conn_source[inside & ~np.isin(self._conn_source, neurons)])
        ancestors = self._ancestors(upstream)
        loop = sorted(set(ancestors.tolist()) & set(neurons.tolist()))
        if loop:
            raise ValueError(
                f"stage {k} of the {self.topology.name!r} network is not one-way coupled: the neurons it listens to "
                f"depend on its own neuron(s) {[self.neuron_names[i] for i in loop]}"
            )
        base_params = self.decode(base, check_bounds)
        drives: dict[int, NDArray[np.float64]] = {}

        def drive_for(n_sub: int) -> NDArray[np.float64]:
            """The upstream neurons' outputs at both Heun stages of every substep, ``(T * n_sub, 2, D)``."""
            if n_sub not in drives:
                if not upstream.size:
                    drives[n_sub] = np.zeros((n_steps * n_sub, 2, 0))
                else:
                    args = self._kernel_args(base_params, ancestors, np.zeros(0, dtype=np.intp))  # no outputs needed
                    state0 = self.initial_state(1)
                    _, _, _, div, rec = kernel.integrate(
                        state0.x[:, ancestors], state0.v[:, ancestors], drive=np.zeros((n_steps, 2, 0)), dt=dt,
                        n_steps=n_steps, bound=DIVERGENCE_BOUND, rec_idx=np.searchsorted(ancestors, upstream),
                        parallel=False, substeps=n_sub, **args,
                    )
                    if div[0]:
                        raise ValueError(
                            f"base_genome's upstream neurons {[self.neuron_names[i] for i in upstream]} diverge; "
                            f"stage {k} cannot be fed"
                        )
                    drives[n_sub] = np.ascontiguousarray(rec[0])
            return drives[n_sub]

        if upstream.size:
            drive_for(int(_resolve_substeps(substeps, base_params, dt)[0]))  # a diverging base fails here

        def simulate_stage(values: ArrayLike, return_status: bool = False):
            vals = np.asarray(values, dtype=float)
            if vals.ndim == 1:
                vals = vals[None, :]
            if vals.ndim != 2 or vals.shape[1] != genes.size:
                raise ValueError(f"stage {k} values must have shape (P, {genes.size}), got {np.shape(values)}")
            genomes = np.repeat(base, vals.shape[0], axis=0)
            genomes[:, genes] = vals
            params = self.decode(genomes, check_bounds)
            n_sub = _resolve_substeps(substeps, params, dt)
            state0 = self.initial_state(vals.shape[0])
            args = self._kernel_args(params, neurons, oscillators, upstream)
            out = np.empty((vals.shape[0], n_steps, oscillators.size))
            diverged = np.zeros(vals.shape[0], dtype=bool)
            for count in np.unique(n_sub):
                rows = np.flatnonzero(n_sub == count)
                whole = rows.size == n_sub.size
                part = {key: (val if whole or key in ("indptr", "indices") else val[rows]) for key, val in args.items()}
                o, _, _, d, _ = kernel.integrate(
                    state0.x[rows][:, neurons], state0.v[rows][:, neurons], drive=drive_for(int(count)), dt=dt,
                    n_steps=n_steps, bound=DIVERGENCE_BOUND, substeps=int(count), **part,
                )
                out[rows], diverged[rows] = o, d
            return self._finish(out, diverged, return_status)

        simulate_stage.genes = tuple(genes.tolist())
        simulate_stage.joints = tuple(oscillators.tolist())
        return simulate_stage

    def _ancestors(self, neurons: NDArray[np.intp]) -> NDArray[np.intp]:
        """Sorted ``neurons`` plus every neuron they (transitively) listen to."""
        reached = set(np.asarray(neurons).tolist())
        frontier = set(reached)
        while frontier:
            sources = {int(s) for s in self._conn_source[np.isin(self._conn_target, list(frontier))]}
            frontier = sources - reached
            reached |= frontier
        return np.array(sorted(reached), dtype=np.intp)


class OnlineStep:
    """One output step of :meth:`CPGNetwork.step` (``return_status=True``) for one ``params`` and ``dt``: the
    kernel's :class:`~nao_cpg_env.cpg.kernel.PreparedStep` on arrays made once, so the same outputs bit for
    bit without the per-call checks and set-up (a controller's tick). ``state`` must be finite (a diverged
    row restarted); ``extra_input`` is checked (shape, finite). Made by :meth:`CPGNetwork.online_step`."""

    def __init__(self, prepared: kernel.PreparedStep):
        self._prepared = prepared
        self._r = prepared.args["r"]
        self.shape = self._r.shape  # (P, n_neurons)

    def __call__(self, state: CPGState, extra_input: NDArray[np.float64] | None = None
                 ) -> tuple[CPGState, NDArray[np.float64], NDArray[np.bool_]]:
        """``(new state, y (P, n_out), diverged (P,))``, as ``step(state, params, dt, extra_input, return_status=True)``."""
        r = self._r
        if extra_input is not None:
            extra = np.asarray(extra_input, dtype=float)
            if extra.shape != self.shape or not np.isfinite(extra).all():
                raise ValueError(f"extra_input must be finite with shape {self.shape}, got {extra.shape}")
            r = r + extra
        out, x_end, v_end, diverged = self._prepared(state.x, state.v, r)
        if diverged.any():
            x_end[diverged] = np.nan
            v_end[diverged] = np.nan
        return CPGState(x_end, v_end), out[:, 0], diverged
