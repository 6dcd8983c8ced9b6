"""Type stubs of the extension module behind ``bel``."""

from typing import Any, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

Evidence = dict[str, Union[str, float, Sequence[float]]]

class BelError(Exception):
    """An error bel reports (bad input, a size past a limit, a device failure)."""

class Network:
    """A network read once: BIF, XMLBIF, Hugin .net, UAI or bel's JSON (optionally .gz)."""

    def __init__(self, path: str) -> None: ...
    @property
    def kind(self) -> str:
        """``discrete``, ``clg``, ``augmented`` or ``markov``."""
    @property
    def variables(self) -> list[tuple[str, list[str]]]:
        """The discrete variables in the network's order, each ``(name, states)``."""
    def infer(
        self,
        evidence: Optional[Evidence] = None,
        *,
        method: str = "exact",
        backend: Optional[str] = None,
        seed: int = 1,
    ) -> dict[str, Any]:
        """The posterior as ``bel infer`` prints it: ``log_prob_evidence``, ``marginals``
        (``{variable: {state: p}}``) and, with continuous nodes, ``continuous``
        (``{name: {"mean", "variance"}}``). A string is a state, a number a continuous value,
        a list a likelihood vector. ``method``: ``exact``, ``enumerate:K`` or ``lw:N``."""
    def infer_batch(
        self, evidence: npt.NDArray[np.int64], *, backend: Optional[str] = None
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Exact marginals ``[cases, variables, states]`` and log P(e) ``[cases]`` of a discrete
        network; ``evidence[i, v]`` is a state index or -1. An impossible case has log P(e)
        ``-inf`` and zero marginals."""
    def sample(self, cases: int, *, seed: int = 1, missing: float = 0.0) -> npt.NDArray[np.int64]:
        """``cases`` forward samples of a discrete network, ``[cases, variables]`` state
        indices, -1 for the share ``missing`` of cells left out at random (``bel sample``'s)."""
    def learn(
        self,
        data: npt.NDArray[np.int64],
        *,
        pseudo_count: float = 0.0,
        iterations: int = 100,
        start: str = "given",
        seed: int = 1,
    ) -> tuple["Network", npt.NDArray[np.float64]]:
        """This network's CPTs learned from ``data`` (state indices, -1 missing): counts or EM.
        Returns the learned network and the log-likelihood of each EM iteration."""

def infer(
    path: str,
    evidence: Optional[Evidence] = None,
    *,
    method: str = "exact",
    backend: Optional[str] = None,
    seed: int = 1,
) -> dict[str, Any]:
    """``Network(path).infer(evidence, ...)``."""

def track(
    model: str,
    observations: str,
    *,
    method: str = "exact",
    backend: Optional[str] = None,
    seed: int = 1,
    model_seed: int = 2024,
) -> list[dict[str, Any]]:
    """Every sequence of an observations CSV through a DBN or hybrid DBN JSON: per sequence
    ``marginals`` ``[steps, variables, states]``, ``log_likelihood``, ``seconds``, and for a
    hybrid DBN ``means`` and ``variances`` ``[steps, continuous variables]``."""

def track_runs(
    model: str,
    discrete: npt.NDArray[np.int64],
    continuous: npt.NDArray[np.float64],
    *,
    method: str = "exact",
    backend: Optional[str] = None,
    seed: int = 1,
) -> dict[str, Any]:
    """A batch of runs of a hybrid DBN (a JSON file or ``rwgs``) filtered in parallel:
    ``discrete`` ``[runs, steps, variables]`` state indices (-1 unobserved) and ``continuous``
    ``[runs, steps, variables]`` values (NaN unobserved). Returns ``marginals`` ``[runs, steps,
    variables, states]``, ``means`` and ``variances`` ``[runs, steps, continuous variables]``,
    ``log_likelihood`` ``[runs]`` and ``seconds``; run ``i``'s particle filter is seeded
    ``seed + i``."""

def sample(
    model: str, steps: int, *, seed: int = 1, model_seed: int = 2024, observed_only: bool = False
) -> dict[str, Any]:
    """A sequence from a DBN or hybrid DBN (a JSON file, ``bat``, ``water`` or ``rwgs``), every
    variable: ``discrete`` ``[steps, variables]`` state indices and ``discrete_names``, and for
    a hybrid DBN ``continuous`` ``[steps, variables]`` and ``continuous_names``; the draws of
    ``bel sample --all`` with the same seed. With ``observed_only`` the unobserved variables
    are hidden (-1, NaN): the evidence a tracker sees."""

def learn(
    model: str,
    observations: str,
    *,
    iterations: int = 100,
    online: bool = False,
    seed: int = 1,
    model_seed: int = 2024,
) -> dict[str, Any]:
    """EM on a DBN's structure from an observations CSV: ``model`` (the learned DBN as bel's
    JSON text, what ``bel learn`` writes), ``log_likelihood`` (per iteration, then final) and
    ``sequences``."""

def register(
    model: str, scan: str, *, samples: Optional[int] = None, backend: Optional[str] = None
) -> dict[str, Any]:
    """Correlated-correspondence registration of a model mesh onto a scan (PLY, OBJ, OFF, STL):
    ``correspondence`` ``[model vertices]`` (-1 where the scan lacks one), ``deformed``
    ``[model vertices, 3]``, ``completed`` and ``completed_faces``, ``energy``,
    ``bp_iterations``."""

def articulate(
    meshes: list[str], *, parts: Optional[int] = None, backend: Optional[str] = None
) -> dict[str, Any]:
    """An articulated model from meshes of one object in several poses (the first the rest pose,
    vertex i the same point in each): ``labels`` ``[vertices]``, ``rotations``
    ``[parts, meshes, 3, 3]``, ``translations`` ``[parts, meshes, 3]``, ``joints`` (dicts:
    ``parts``, ``point``, ``contacts``, ``movement``, ``in_tree``), ``rms`` ``[meshes]``, ``parts``."""

def object_map(inputs: list[str], *, appearance: bool = True, backend: Optional[str] = None) -> dict[str, Any]:
    """An object map of walls and doors from ``["sim:SEED"]`` or CARMEN logs: ``segments``
    ``[segments, 4]``, ``classes``, ``probabilities``, ``doors`` (dicts: ``hinge``, ``width``,
    ``moved``, ``angles``), ``rms`` and, for the simulator, ``score``."""

def slam(
    dataset: str = "victoria-park",
    *,
    algo: str = "fastslam2",
    particles: int = 1,
    seed: int = 1,
    backend: Optional[str] = None,
    scans: Optional[int] = None,
) -> dict[str, Any]:
    """A SLAM run (``algo``: fastslam2, fastslam1, ekf or tjtf[:width=W], as ``bel slam``):
    ``trajectory`` ``[poses, 4]`` (t, x, y, heading), ``landmarks``
    ``[landmarks, 2]``, ``rms_gps_m``, ``rms_truth_m``, ``mean_nees``, ``scans``, ``seconds``."""

def quadrature(rule: str, dim: int) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Nodes ``[n, dim]`` and weights ``[n]`` of ``gh:N``, ``ut3``, ``stroud5`` or ``smolyak:K``
    for the standard normal."""
