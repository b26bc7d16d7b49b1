"""The topology measure T of 5.5.3 ("Topology Evaluation"), one step k-1 -> k.

The algorithm as printed, for each mobile sensor i:

* if |N_i^alpha| changes: T_i = abs(|N_i^alpha(k)| - |N_i^alpha(k-1)|);
* else, if |N_i^alpha| is the same but the indices change: T_i = number of index changes;
* else T_i = 0;

and T = sum_i T_i. T = 0: the topology did not change.

"Number of index changes" is not defined in the text. We take the number of neighbours that
were replaced: |N_i(k-1) symmetric-difference N_i(k)| / 2 (with equal sizes the symmetric
difference has as many leavers as joiners, so this is an integer; {1, 2, 3} -> {1, 4, 5}
gives 2). As printed, a size change counts only the size difference, even when other
neighbours were replaced too ({1, 2} -> {3} gives 1, not 3); we keep that.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

__all__ = ["topology_step"]


def topology_step(prev_neighbours: Sequence[Iterable[int]], cur_neighbours: Sequence[Iterable[int]]
                  ) -> tuple[int, np.ndarray]:
    """T and T_i (n,) int between two steps.

    ``prev_neighbours[i]`` / ``cur_neighbours[i]``: the ids of N_i^alpha at k-1 and k (sets,
    lists or arrays of agent ids; the same n agents in the same order).
    """
    if len(prev_neighbours) != len(cur_neighbours):
        raise ValueError(f"{len(prev_neighbours)} agents at k-1 but {len(cur_neighbours)} at k")
    t_i = np.zeros(len(cur_neighbours), dtype=np.int64)
    for i, (prev, cur) in enumerate(zip(prev_neighbours, cur_neighbours)):
        p, c = {int(x) for x in prev}, {int(x) for x in cur}
        if len(p) != len(c):
            t_i[i] = abs(len(c) - len(p))
        else:
            t_i[i] = len(p ^ c) // 2
    return int(t_i.sum()), t_i
