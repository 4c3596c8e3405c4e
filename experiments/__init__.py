"""Experiments above the simulated robot and the detector: the paper's Section IV (``mrr reproduce``).

They simulate with :mod:`sim_bus`, detect with :mod:`module_agent` exactly as ``mrr detect`` does,
and score the result (:mod:`experiments.scoring`). Needs the optional ``sim`` install.
"""

__all__: list[str] = []
