"""The two measures of how well a design did, each defined once.

- A design's *evaluation return* (`evaluation_return`) is the mean return of deterministic
  evaluation episodes (the mean action of its trained controller, no exploration noise), all
  of one stated length. `verify`, the advisor's calibration and `store info` use it: it
  measures the robot, not the luck of one noisy training episode.
- The paper's *best episodic return* (`best_episodic_return`) is the best return of any
  training episode of the design, the statistic of the paper's Fig. 3. It stays where the
  paper's results are reproduced (`report`, the co-adaptation results, the GNN predictor's
  dataset).

Evaluation episodes are stored with the purpose "evaluation" in their provenance
(sgmorph.store.provenance); training skips them unless asked.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

def evaluation_return(returns: Sequence[float]) -> float:
    """A design's evaluation return: the mean return of its deterministic evaluation episodes."""
    if len(returns) == 0:
        raise ValueError("an evaluation return needs at least one evaluation episode")
    return float(np.mean(np.asarray(returns, dtype=np.float64)))


def best_episodic_return(returns: Sequence[float]) -> float:
    """The paper's best episodic return (its Fig. 3): the best return of a design's episodes."""
    if len(returns) == 0:
        raise ValueError("a best episodic return needs at least one episode")
    return float(np.max(np.asarray(returns, dtype=np.float64)))
