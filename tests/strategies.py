"""Hypothesis strategies for swarm states and parameter sets."""

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

coord = st.floats(min_value=-60.0, max_value=60.0, allow_nan=False, allow_infinity=False)


def positions(min_n: int = 2, max_n: int = 12):
    """(N, 3) positions with no two agents closer than 1 mm (ties make ranges ambiguous)."""

    def distinct(p: np.ndarray) -> bool:
        d = np.linalg.norm(p[:, None] - p[None], axis=2)
        np.fill_diagonal(d, np.inf)
        return bool(d.min() > 1e-3)

    return st.integers(min_n, max_n).flatmap(
        lambda n: arrays(np.float64, (n, 3), elements=coord).filter(distinct)
    )
