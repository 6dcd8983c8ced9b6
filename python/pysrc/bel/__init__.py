"""bel: probabilistic reasoning over sensor data, with WGSL compute kernels and exact rayon CPU twins.

The functions here are bel's Rust front doors: exact and approximate inference on Bayesian, CLG
and Markov networks (any format bel reads), DBN and hybrid DBN tracking, SLAM runs, mesh
registration, articulated models, object maps of walls and doors, and the quadrature rules.
Arrays come back as numpy arrays; the GIL is released while bel works, so threads run bel calls
in parallel. Errors are ``bel.BelError`` with the message the ``bel`` CLI prints. ``backend`` is
``"cpu"``, ``"gpu"`` or ``"auto"`` (default: ``BEL_BACKEND``, else auto).

    >>> import bel
    >>> answer = bel.infer("data/bayesian-networks/asia.bif", {"xray": "yes"})
    >>> round(answer["marginals"]["lung"]["yes"], 4)
    0.4888
"""

from ._bel import BelError, Network, articulate, infer, learn, object_map, quadrature, register, sample, slam, track, track_runs

__all__ = [
    "BelError",
    "Network",
    "articulate",
    "infer",
    "learn",
    "object_map",
    "quadrature",
    "register",
    "sample",
    "slam",
    "track",
    "track_runs",
]
