"""Binary genes: each real parameter a fixed number of binary digits decoded onto its bounds.

As the Sheffield GA toolbox's ``bs2rv``: a gene of ``b`` bits holding the unsigned
integer ``k`` (most significant bit first) decodes to ``lower + (upper - lower) * k /
(2**b - 1)``, so all-zeros is ``lower`` and all-ones is ``upper``. With ``coding="gray"``
(the toolbox's other code) the bits are the reflected Gray code of ``k``: neighbouring
levels differ in one bit, so a single bit flip can always move a gene one level.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray


#: Gene codes of the Sheffield toolbox.
CODINGS: tuple[str, ...] = ("binary", "gray")


@dataclass(frozen=True)
class BinaryCodec:
    """Maps ``(P, n_genes * bits)`` bit arrays to ``(P, n_genes)`` real values and back."""

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    bits: int = 10
    names: tuple[str, ...] | None = None
    #: "binary" (plain, the paper's default reading) or "gray" (reflected Gray code).
    coding: str = "binary"
    _weights: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower, dtype=float).reshape(-1)
        upper = np.asarray(self.upper, dtype=float).reshape(-1)
        if lower.shape != upper.shape:
            raise ValueError(f"lower has {lower.size} genes but upper has {upper.size}")
        if not 1 <= int(self.bits) <= 52:
            raise ValueError(f"bits per gene must be in 1..52, got {self.bits}")
        names = tuple(self.names) if self.names is not None else tuple(f"gene {i}" for i in range(lower.size))
        if len(names) != lower.size:
            raise ValueError(f"{len(names)} gene names for {lower.size} genes")
        bad = np.flatnonzero(~(np.isfinite(lower) & np.isfinite(upper) & (upper >= lower)))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"gene {names[i]!r}: bounds [{lower[i]}, {upper[i]}] are not finite with upper >= lower")
        if self.coding not in CODINGS:
            raise ValueError(f"coding must be one of {CODINGS}, got {self.coding!r}")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "bits", int(self.bits))
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "_weights", 2.0 ** np.arange(self.bits - 1, -1, -1))

    @property
    def n_genes(self) -> int:
        return int(self.lower.size)

    @property
    def n_bits(self) -> int:
        """Length of one chromosome."""
        return self.n_genes * self.bits

    @property
    def levels(self) -> int:
        """Largest integer a gene holds, ``2**bits - 1``."""
        return 2**self.bits - 1

    def decode(self, chromosomes: ArrayLike) -> NDArray[np.float64]:
        """Real values ``(P, n_genes)`` of bit arrays ``(P, n_bits)`` (or one ``(n_bits,)``)."""
        chrom = np.asarray(chromosomes)
        if chrom.shape[-1] != self.n_bits:
            raise ValueError(f"chromosomes have {chrom.shape[-1]} bits, expected {self.n_genes} genes x {self.bits} = {self.n_bits}")
        genes = chrom.reshape(*chrom.shape[:-1], self.n_genes, self.bits)
        if self.coding == "gray":  # binary digit i = XOR of the Gray digits 0..i
            genes = np.bitwise_xor.accumulate(genes.astype(np.uint8), axis=-1)
        ints = genes.astype(float) @ self._weights
        return self.lower + (self.upper - self.lower) * ints / self.levels

    def encode(self, values: ArrayLike) -> NDArray[np.uint8]:
        """Bit arrays of the gene levels nearest to ``values`` (clipped to the bounds)."""
        vals = np.asarray(values, dtype=float)
        if vals.shape[-1] != self.n_genes:
            raise ValueError(f"values have {vals.shape[-1]} genes, expected {self.n_genes}")
        span = np.where(self.upper > self.lower, self.upper - self.lower, 1.0)
        ints = np.rint(np.clip((vals - self.lower) / span, 0.0, 1.0) * self.levels).astype(np.int64)
        shifts = np.arange(self.bits - 1, -1, -1)
        if self.coding == "gray":
            ints = ints ^ (ints >> 1)
        bits = (ints[..., None] >> shifts) & 1
        return bits.reshape(*vals.shape[:-1], self.n_bits).astype(np.uint8)
