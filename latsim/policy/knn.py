"""KNNPolicy: the paper's deterministic k-nearest-neighbour proxy for a learned policy.

Fitting: observations ``(N, n)`` and action chunks ``(N, Tp, d)`` from resampled
demonstrations are quantile-normalised (observations per dimension, actions per action
dimension), and the normalised observations are scaled by ``sqrt(1/d_m)`` per modality
(paper, "Policy instantiation"). Prediction (``To = 1``): the newest observation is
embedded the same way, its ``k`` nearest training observations are found by Euclidean
distance, the mean of their normalised action chunks is de-normalised and returned as an
:class:`~latsim.chunk.ActionChunk` anchored at the observation's pose.

The search runs on one BLAS thread, so its latency stays predictable when cores are shared.

Neighbour rule, exactly: the ``k`` training rows with the smallest squared distance
``sum_j (e_j - q_j)**2`` (``e`` the embedded row, ``q`` the embedded query, summed row-wise
by numpy), ties broken by the lower training index. A fast search proposes ``k + 16``
candidates: the rows with the smallest ``|e|^2 - 2 e.q`` (row norms precomputed, one
matrix-vector product per query, ``np.argpartition``). They are re-ranked by that rule, and
if the candidate list could hide a tie at the ``k``-th place (its farthest candidate is
within the search's rounding error of the ``k``-th), all ``N`` rows are ranked instead. So
the output depends on the data and the query only, not on search internals or the order of
ties.

The rounding error, with ``u = eps / 2``, ``gamma_m = m u / (1 - m u)``, ``M`` the largest
``|e|^2`` and ``Q = |q|^2``: for every row, ``D = |e - q|^2`` (exact) is within
``gamma_{n+2} D`` of the rule's value ``s`` (a rounded difference, a rounded square, a sum
of ``n`` non-negative terms in any order), and ``D - Q`` is within ``gamma_{n+1} (|e|^2 +
2 |e| |q|)`` of the search's value ``t`` (each dot product within ``gamma_n`` of its
absolute terms in any summation order, with or without FMA, then one subtraction). Both are
at most ``B = (sqrt(M) + sqrt(Q))^2`` times their ``gamma``, so ``|s - t - Q| <= T =
gamma_{2n+3} B``. A row ``r`` the search left out has ``t_r >= t_c`` for every candidate
``c``, hence ``s_r >= s_c - 2T``: it can tie with or beat the ``k``-th candidate only if the
farthest candidate is within ``2T`` of the ``k``-th. The check uses twice ``2T``, which also
covers the rounding of ``M``, ``Q`` and the comparison, plus ``8 n`` smallest subnormals
for products that underflow.

The proof needs only ``|s_r - t_r - K| <= T`` for every row, with ``K`` the same for all rows
of one query, so two cheaper searches fit it with their own ``T`` (each from the same
``B``), and the check above keeps the output the rule's whatever the search:

- Working set: the product runs in float32 on a float32 copy of the embedded rows (half the
  bytes the query reads; the rows are pushed out of cache between queries inside a
  rollout). Rounding both operands to float32 and the float32 dot product put each product
  within ``gamma32_{n+2} |e| |q|`` of ``e.q`` (``gamma32`` with ``u = eps32 / 2``), so ``T =
  (gamma32_{n+3} + gamma_{n+1} + gamma_{n+2}) B``, plus ``16 (n + 3) (1 + sqrt(B))``
  smallest float32 subnormals for underflow. Used when no product can overflow (``|q|`` and
  ``sqrt(M) |q|`` below ``1e30``), the float64 product otherwise.
- A repeated block: when the largest modality block of the query (the HOG of a rollout
  without camera, a constant) has the same bits as the previous query's, the rule's terms of
  that block are summed once per row for that value, and the search is ``t = (|e_rest|^2 +
  sum_block (e_j - q_j)^2) - 2 e_rest.q_rest``: a product over the other ``n_rest``
  dimensions only (15 for the paper's layout). ``T = (gamma_{n+3} + gamma_{n+2}) B``.

The repeated-block query runs compiled (:mod:`latsim.policy._knn_kernel`, numba, cached on
disk; :func:`compile_kernels` before forking workers): the embedding, the search, the
candidates' re-ranking by the rule, the tie check and the mean chunk in one call, no BLAS,
every output bit-identical to the numpy path (which stays: for the other queries, for a
possible tie, which ranks every row, and as the tests' oracle). Its dot products
``e_rest.q_rest`` are summed column by column, not in BLAS's order; the bound above holds
for any order, so ``T`` is the same. The rule's distances it computes as numpy does, with
the partial sums of numpy's pairwise tree that lie inside the block summed once per block
value.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import threading
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt
from threadpoolctl import ThreadpoolController  # type: ignore[import-untyped]

from latsim.atomic import json_text, write_directory_atomic
from latsim.chunk import ActionChunk, FloatArray
from latsim.errors import ConfigError, DataError
from latsim.policy.fields import (
    require_float,
    require_int,
    require_int_list,
    require_mapping,
    require_str,
)
from latsim.policy.modality import (
    layout_from_dict,
    layout_to_dict,
    modality_weights,
    scale_by_modality,
)
from latsim.policy.normalization import PAPER_QUANTILES, QuantileNormalizer
from latsim.policy.observation import Observation
from latsim.policy.protocol import latest_observation
from latsim.sensing.layout import ObservationLayout

IntArray = npt.NDArray[np.intp]

POLICY_FILE = "policy.json"
"""Hyper-parameters, layout, normalisers, demo metadata and the arrays' digest."""
ARRAYS_FILE = "arrays.npz"
"""The training data: ``observations (N, n)`` and ``actions (N, Tp, d)``, float64."""
FORMAT = "latsim.knn-policy"
FORMAT_VERSION = 2

PAPER_K = 5
PAPER_DT = 0.1
_EXTRA_CANDIDATES = 16
_EPS = float(np.finfo(np.float64).eps)
_SMALLEST_SUBNORMAL = float(np.finfo(np.float64).smallest_subnormal)
_EPS32 = float(np.finfo(np.float32).eps)
_SMALLEST_SUBNORMAL32 = float(np.finfo(np.float32).smallest_subnormal)
_BLAS_LIMIT_LOCK = threading.Lock()
"""Held while a query limits BLAS to one thread (the limit is process-wide), and while a
query reads or writes the repeated-block cache."""
_KERNEL: ModuleType | None = None
""":mod:`latsim.policy._knn_kernel` once :func:`_kernel` has loaded it."""


def _kernel() -> ModuleType:
    """:mod:`latsim.policy._knn_kernel`, imported (its kernel compiled or loaded from numba's
    on-disk cache) on first use: numba is a heavy import that ``import latsim.policy`` does
    not need."""
    global _KERNEL
    if _KERNEL is None:
        from latsim.policy import _knn_kernel

        _KERNEL = _knn_kernel
    return _KERNEL


def compile_kernels() -> None:
    """Compile (or load from numba's on-disk cache) the k-NN policy's kernel now: a parent
    calls it before forking workers, which then inherit it instead of each loading it (a
    policy loads it at its first repeated-block query otherwise)."""
    kernel = _kernel()
    # block_plan calls it from Python at a policy's first compiled query: compiled here too
    kernel.sum_plan(1)


def _numpy_blas_libraries() -> tuple[Any, ...]:
    """threadpoolctl's controllers of the BLAS numpy's products call, all BLAS if unknown.

    Other packages load their own BLAS (scipy, scikit-learn) that numpy never calls; limiting
    them too costs about 2 us per library per query. numpy's own is the one its wheel ships
    (``numpy.libs`` beside the package, or inside it); a numpy linked against a system BLAS
    (conda, distributions) matches none, and then every BLAS is limited.
    """
    libraries = tuple(ThreadpoolController().select(user_api="blas").lib_controllers)
    package = Path(np.__file__).resolve().parent
    homes = (package, package.parent / "numpy.libs")
    own = tuple(
        library
        for library in libraries
        if any(Path(library.filepath).resolve().is_relative_to(home) for home in homes)
    )
    return own if own else libraries


def _gamma(m: int, eps: float) -> float:
    """``gamma_m = m u / (1 - m u)`` with ``u = eps / 2``: the bound of ``m`` roundings."""
    mu = m * eps / 2.0
    return mu / (1.0 - mu)


def _training_array(value: Any, name: str, ndim: int) -> FloatArray:
    want = "(N, n)" if ndim == 2 else "(N, Tp, d)"
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(
            f"{name} must be a numeric array {want}, got {type(value).__name__}"
        ) from exc
    if array.ndim != ndim or array.size == 0:
        raise DataError(f"{name} must have shape {want} with every size >= 1, got {array.shape}")
    finite = np.isfinite(array)
    if not finite.all():
        bad = tuple(np.argwhere(~finite)[0].tolist())
        raise DataError(f"{name} must be finite, found {float(array[bad])!r} at index {list(bad)}")
    array.setflags(write=False)
    return array


def _json_metadata(metadata: Mapping[str, Any] | None) -> dict[str, Any]:
    if metadata is None:
        return {}
    if not isinstance(metadata, Mapping):
        raise ConfigError(f"metadata must be a mapping, got {type(metadata).__name__}")
    try:
        text = json.dumps(dict(metadata), allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"metadata must be JSON-serialisable (finite numbers): {exc}") from exc
    result: dict[str, Any] = json.loads(text)
    return result


def _arrays_sha256(observations: FloatArray, actions: FloatArray) -> str:
    digest = hashlib.sha256()
    for name, array in (("observations", observations), ("actions", actions)):
        digest.update(f"{name}:{array.shape}:<f8;".encode())
        digest.update(np.ascontiguousarray(array, dtype="<f8").tobytes())
    return digest.hexdigest()


class KNNPolicy:
    """Deterministic k-NN policy with ``To = 1`` (see the module docstring for the rule).

    Build it with :meth:`fit` or :meth:`load`. The constructor takes already fitted
    normalisers (that is what :meth:`load` does).

    :param observations: training observations ``(N, n)``, finite.
    :param actions: their action chunks ``(N, Tp, d)``, relative to each observation's pose.
    :param layout: the modality blocks of the observation vector (``layout.dim == n``).
    :param observation_normalizer: fitted on *observations* (``dim == n``).
    :param action_normalizer: fitted on *actions* (``dim == d``).
    :param k: neighbours averaged, ``1 <= k <= N`` (paper: 5).
    :param dt: period (s) between predicted actions (paper: 0.1, the 10 Hz grid).
    :param metadata: JSON-serialisable description of the demonstrations the data came from
        (conventionally ``dataset``, ``episodes``, ``content_hash``); saved with the policy.
    :raises DataError: on malformed arrays or dimensions that do not fit together.
    :raises ConfigError: on a bad ``k``, ``dt`` or metadata.
    """

    def __init__(
        self,
        observations: Any,
        actions: Any,
        layout: ObservationLayout,
        observation_normalizer: QuantileNormalizer,
        action_normalizer: QuantileNormalizer,
        *,
        k: int = PAPER_K,
        dt: float = PAPER_DT,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ConfigError(f"k must be an integer >= 1, got {k!r}")
        if (
            isinstance(dt, bool)
            or not isinstance(dt, int | float)
            or not (math.isfinite(dt) and dt > 0.0)
        ):
            raise ConfigError(f"dt must be a finite period > 0 s, got {dt!r}")
        obs = _training_array(observations, "observations", 2)
        act = _training_array(actions, "actions", 3)
        n_samples, obs_dim = obs.shape
        if act.shape[0] != n_samples:
            raise DataError(
                f"actions must hold one chunk per observation: {n_samples} observations but "
                f"actions of shape {act.shape}"
            )
        if layout.dim != obs_dim:
            raise DataError(
                f"observations have n = {obs_dim} dimensions but the layout {layout.names} with "
                f"sizes {layout.sizes} describes {layout.dim}"
            )
        if observation_normalizer.dim != obs_dim:
            raise DataError(
                f"observation normaliser has {observation_normalizer.dim} dimensions, "
                f"observations have {obs_dim}"
            )
        if action_normalizer.dim != act.shape[2]:
            raise DataError(
                f"action normaliser has {action_normalizer.dim} dimensions, actions have "
                f"d = {act.shape[2]}"
            )
        if k > n_samples:
            raise ConfigError(
                f"k = {k} neighbours needs at least {k} training samples, got {n_samples}"
            )
        self._k = int(k)
        self._dt = float(dt)
        self._observations = obs
        self._actions = act
        self._layout = layout
        self._observation_normalizer = observation_normalizer
        self._action_normalizer = action_normalizer
        self._metadata = _json_metadata(metadata)
        self._sha256 = _arrays_sha256(obs, act)
        self._weights = modality_weights(layout)
        embedded = np.ascontiguousarray(
            scale_by_modality(layout, observation_normalizer.transform(obs))
        )
        embedded.setflags(write=False)
        self._embedded = embedded
        normalised_actions = action_normalizer.transform(act)
        normalised_actions.setflags(write=False)
        self._normalised_actions = normalised_actions
        sq_norms = np.einsum("ij,ij->i", embedded, embedded)
        sq_norms.setflags(write=False)
        self._sq_norms = sq_norms
        self._max_norm = math.sqrt(float(np.max(sq_norms)))
        # The tie check's bound (module docstring): 4T = tolerance_factor * B + tolerance_floor.
        self._tolerance_factor = 2.0 * (2 * obs_dim + 3) * _EPS
        self._tolerance_floor = 8.0 * obs_dim * _SMALLEST_SUBNORMAL
        self._n_candidates = min(n_samples, self._k + _EXTRA_CANDIDATES)
        # The float32 search (module docstring, "Working set"): half the bytes per query.
        with np.errstate(over="ignore"):  # rows beyond float32 range: the float64 search
            embedded32 = embedded.astype(np.float32)
        self._embedded32: npt.NDArray[np.float32] | None = (
            embedded32 if bool(np.isfinite(embedded32).all()) else None
        )
        self._tolerance_factor32 = 4.0 * (
            _gamma(obs_dim + 3, _EPS32) + _gamma(obs_dim + 1, _EPS) + _gamma(obs_dim + 2, _EPS)
        )
        self._tolerance_floor32 = 16.0 * (obs_dim + 3) * _SMALLEST_SUBNORMAL32
        # The repeated-block search (module docstring): the largest modality block, if the
        # layout has others, whose value a query may repeat (a camera-less rollout's HOG).
        self._block: slice | None = None
        if len(layout.sizes) > 1:
            largest = max(layout.names, key=layout.modality_dim)
            block = layout.slice(largest)
            rest = np.ones(obs_dim, dtype=bool)
            rest[block] = False
            self._block = block
            index = np.flatnonzero(rest)
            contiguous = bool(np.all(np.diff(index) == 1))
            # a slice where the other blocks are contiguous (the paper's layout): no gather
            self._rest_index: slice | IntArray = (
                slice(int(index[0]), int(index[-1]) + 1) if contiguous else index
            )
            # column-major: BLAS runs the product down long columns (7 against 11 us at
            # N = 2535, 15 columns)
            embedded_rest = np.asfortranarray(embedded[:, self._rest_index])
            embedded_rest.setflags(write=False)
            self._embedded_rest = embedded_rest
            self._rest_sq_norms = np.einsum("ij,ij->i", embedded_rest, embedded_rest)
        self._tolerance_factor_block = 4.0 * (_gamma(obs_dim + 3, _EPS) + _gamma(obs_dim + 2, _EPS))
        self._seen_block: FloatArray | None = None
        self._block_base: FloatArray | None = None
        self._block_sq_norm = 0.0
        self._blas_libraries = _numpy_blas_libraries()
        # The compiled repeated-block query's constant arguments (latsim.policy._knn_kernel):
        # only with a block and fewer candidates than rows (else every row is ranked).
        self._kernel_ints: npt.NDArray[np.int64] | None = None
        if self._block is not None and self._n_candidates < n_samples:
            normalizer = observation_normalizer
            self._kernel_embedding = np.stack(
                [normalizer.lower, normalizer._scale, normalizer._shift, self._weights]
            )
            self._kernel_inverse = np.stack(
                [action_normalizer._shift, action_normalizer._half_range, action_normalizer.lower]
            )
            self._kernel_rest_t = self._embedded_rest.T
            start, stop, _ = self._block.indices(obs_dim)
            self._kernel_ints = np.array([start, stop, self._k, self._n_candidates], np.int64)
            # [0]: the repeated block's |q_block|^2, set with the block's base
            self._kernel_floats = np.array(
                [0.0, self._max_norm, self._tolerance_factor_block, self._tolerance_floor]
            )
            # numpy's pairwise tree of a row (set at the first compiled query) and the state
            # of the block value it was prepared for (prepare_block)
            self._kernel_plan: npt.NDArray[np.int64] | None = None
            self._kernel_cached: npt.NDArray[np.int64] | None = None
            self._kernel_leaves = 0
            self._kernel_prepared: FloatArray | None = None
            self._kernel_raw_block: FloatArray | None = None
            self._kernel_leaf_sums: FloatArray | None = None

    @classmethod
    def fit(
        cls,
        observations: Any,
        actions: Any,
        layout: ObservationLayout,
        metadata: Mapping[str, Any] | None = None,
        *,
        k: int = PAPER_K,
        dt: float = PAPER_DT,
        q_lower: float = PAPER_QUANTILES[0],
        q_upper: float = PAPER_QUANTILES[1],
    ) -> KNNPolicy:
        """Fit the normalisers on the demonstrations and build the policy.

        :param observations: ``(N, n)`` observations on the 10 Hz grid.
        :param actions: ``(N, Tp, d)`` chunks ``a_{t+i} = x_{t+i} - x_t``.
        :param layout: modality blocks of the observation vector.
        :param metadata: see the class docstring.
        :param q_lower: lower normalisation quantile (paper 0.01).
        :param q_upper: upper normalisation quantile (paper 0.99).
        """
        obs = _training_array(observations, "observations", 2)
        act = _training_array(actions, "actions", 3)
        return cls(
            obs,
            act,
            layout,
            QuantileNormalizer.fit(obs, q_lower, q_upper),
            QuantileNormalizer.fit(act, q_lower, q_upper),
            k=k,
            dt=dt,
            metadata=metadata,
        )

    @property
    def obs_horizon(self) -> int:
        """``To = 1``: the policy looks at the newest observation only."""
        return 1

    @property
    def pred_horizon(self) -> int:
        """``Tp``, the length of the training chunks (paper: 16)."""
        return int(self._actions.shape[1])

    @property
    def dt(self) -> float:
        """Period (s) between predicted actions."""
        return self._dt

    @property
    def k(self) -> int:
        """Number of neighbours averaged."""
        return self._k

    @property
    def n_samples(self) -> int:
        """Number ``N`` of training observations."""
        return int(self._observations.shape[0])

    @property
    def observation_dim(self) -> int:
        """Length ``n`` of an observation vector."""
        return int(self._observations.shape[1])

    @property
    def action_dim(self) -> int:
        """Dimension ``d`` of an action (and of the anchor pose)."""
        return int(self._actions.shape[2])

    @property
    def layout(self) -> ObservationLayout:
        """The modality blocks of the observation vector."""
        return self._layout

    @property
    def observation_normalizer(self) -> QuantileNormalizer:
        """The observation normaliser (fitted on the training observations)."""
        return self._observation_normalizer

    @property
    def action_normalizer(self) -> QuantileNormalizer:
        """The action normaliser (fitted on the training chunks)."""
        return self._action_normalizer

    @property
    def observations(self) -> FloatArray:
        """Training observations ``(N, n)``, read-only."""
        return self._observations

    @property
    def actions(self) -> FloatArray:
        """Training action chunks ``(N, Tp, d)``, read-only."""
        return self._actions

    @property
    def metadata(self) -> dict[str, Any]:
        """A copy of the demonstrations' metadata."""
        return copy.deepcopy(self._metadata)

    @property
    def content_sha256(self) -> str:
        """SHA-256 of the training arrays (shapes and float64 bytes), as saved."""
        return self._sha256

    def embed(self, vector: Any) -> FloatArray:
        """Normalise an observation vector ``(n,)`` and scale it per modality.

        :raises DataError: on a wrong shape or a non-finite entry.
        """
        array = np.asarray(vector, dtype=np.float64)
        if array.shape != (self.observation_dim,):
            raise DataError(
                f"observation vector must have shape ({self.observation_dim},) for this policy, "
                f"got {array.shape}"
            )
        finite = np.isfinite(array)
        if not finite.all():
            bad = int(np.argmin(finite))
            raise DataError(
                f"observation vector must be finite, found {float(array[bad])!r} at index {bad}"
            )
        # transform and scale_by_modality without their checks (done above): the same numbers
        embedded = self._observation_normalizer.transform_checked(array)
        np.multiply(embedded, self._weights, out=embedded)
        return embedded

    def _squared_distances(self, rows: IntArray | None, query: FloatArray) -> FloatArray:
        """The rule's ``sum_j (e_j - q_j)**2`` of the given rows (all if None)."""
        if rows is None:
            differences = self._embedded - query
        else:
            differences = np.take(self._embedded, rows, axis=0)
            differences -= query
        np.square(differences, out=differences)
        result: FloatArray = differences.sum(axis=1)
        return result

    def _search_values(self, query: FloatArray) -> tuple[FloatArray, float]:
        """Every row's search value ``t`` and the check's tolerance ``4T`` (module docstring).

        Called with the BLAS limit held.
        """
        block = self._block
        if block is not None:
            query_block = query[block]
            seen = self._seen_block
            if seen is not None and np.array_equal(seen, query_block):
                base = self._block_base
                if base is None:
                    # The block's rule terms of every row, once per repeated block value.
                    differences = self._embedded[:, block] - query_block
                    np.square(differences, out=differences)
                    base = self._rest_sq_norms + differences.sum(axis=1)
                    self._block_base = base
                    self._block_sq_norm = float(query_block @ query_block)  # for the kernel
                query_rest = query[self._rest_index]
                values = base - 2.0 * (self._embedded_rest @ query_rest)
                query_sq_norm = float(query_rest @ query_rest) + float(query_block @ query_block)
                root_b = self._max_norm + math.sqrt(query_sq_norm)
                tolerance = self._tolerance_factor_block * root_b * root_b + self._tolerance_floor
                return values, tolerance
            self._seen_block = query_block.copy()
            self._block_base = None
        query_sq_norm = float(query @ query)
        root_q = math.sqrt(query_sq_norm)
        embedded32 = self._embedded32
        # float32 only where no product can overflow (NaN/inf bounds fail the check anyway)
        if embedded32 is not None and root_q < 1e30 and self._max_norm * root_q < 1e30:
            products = (embedded32 @ query.astype(np.float32)).astype(np.float64)
            root_b = self._max_norm + root_q
            tolerance = self._tolerance_factor32 * root_b * root_b + self._tolerance_floor32 * (
                1.0 + root_b
            )
        else:
            products = self._embedded @ query
            root_b = self._max_norm + root_q
            tolerance = self._tolerance_factor * root_b * root_b + self._tolerance_floor
        np.multiply(products, -2.0, out=products)
        products += self._sq_norms
        return products, tolerance

    def _candidates(self, query: FloatArray) -> tuple[IntArray, float]:
        """The search: ``k + 16`` rows with the smallest search value, and the tolerance."""
        # One BLAS thread (a process-wide limit, restored on exit): multi-threaded, the product
        # waits for preempted threads whenever the cores are shared (process-pool sweeps, the
        # real-time runner's other threads). N = 2600 on 2 cores, the other one busy: p50 16 ms
        # against 1 ms on one thread. The lock keeps concurrent queries from saving each
        # other's limit as the value to restore (which would leave BLAS single-threaded for
        # good), and guards the repeated-block cache.
        # threadpoolctl's limit() context costs 20-180 us per call (it re-reads every
        # library's info); its two calls per library, get and set, cost about 1 us each.
        with _BLAS_LIMIT_LOCK:
            libraries = self._blas_libraries
            saved = [library.get_num_threads() for library in libraries]
            for library, threads in zip(libraries, saved, strict=True):
                if threads != 1:
                    library.set_num_threads(1)
            try:
                values, tolerance = self._search_values(query)
            finally:
                for library, threads in zip(libraries, saved, strict=True):
                    if threads != 1:
                        library.set_num_threads(threads)
        candidates = np.argpartition(values, self._n_candidates - 1)
        found: IntArray = candidates[: self._n_candidates]
        return found, tolerance

    _compiled_search = True
    """Whether repeated-block queries run compiled (the tests set it false on a policy to
    run its numpy path, the oracle)."""

    def _compiled_query(self, vector: Any) -> tuple[IntArray, FloatArray | None] | None:
        """The neighbours and the mean chunk of a repeated-block query by the compiled
        kernel; the chunk is None after a possible tie (every row ranked) and for chunks of
        one number (the caller averages those). None for a query the numpy path takes (no
        repeated block yet, another block, a bad or non-finite vector)."""
        ints = self._kernel_ints
        if ints is None or self._block_base is None or not self._compiled_search:
            return None
        array = np.asarray(vector, dtype=np.float64)
        if array.shape != (self.observation_dim,):
            return None
        if not array.flags.c_contiguous:
            array = np.ascontiguousarray(array)
        if array.flags.writeable:  # the kernel's one signature: an Observation's vector
            array = array.view()
            array.flags.writeable = False
        kernel = _kernel()
        chosen = np.empty(self._k, dtype=np.intp)
        mean = np.empty(self._actions.shape[1:])
        with _BLAS_LIMIT_LOCK:
            seen = self._seen_block
            base = self._block_base
            if seen is None or base is None:
                return None
            if self._kernel_plan is None:
                start, stop = int(ints[0]), int(ints[1])
                self._kernel_plan, self._kernel_cached, self._kernel_leaves = kernel.block_plan(
                    self.observation_dim, start, stop
                )
            plan, cached = self._kernel_plan, self._kernel_cached
            if self._kernel_prepared is not base:
                # once per repeated block value: its raw values and every row's rule sums
                # over the leaves of numpy's pairwise tree inside the block
                raw = np.empty(len(seen))
                leaf_sums = np.empty((self.n_samples, self._kernel_leaves))
                prepared = kernel.prepare_block(
                    array,
                    self._kernel_embedding,
                    seen,
                    self._embedded,
                    ints,
                    plan,
                    cached,
                    raw,
                    leaf_sums,
                )
                if prepared != kernel.DONE:
                    return None
                self._kernel_prepared = base
                self._kernel_raw_block = raw
                self._kernel_leaf_sums = leaf_sums
                # a new array, not written in place: a shallow copy of the policy shares
                # the old one, and its tolerance must stay its own block's
                floats = self._kernel_floats.copy()
                floats[0] = self._block_sq_norm
                self._kernel_floats = floats
            status = kernel.predict_repeated_block(
                array,
                self._kernel_embedding,
                self._kernel_raw_block,
                base,
                self._kernel_rest_t,
                self._embedded,
                plan,
                cached,
                self._kernel_leaf_sums,
                self._normalised_actions,
                self._kernel_inverse,
                ints,
                self._kernel_floats,
                chosen,
                mean,
            )
        if status == kernel.DONE:
            # one number per chunk: numpy's add.reduce then runs along that one contiguous
            # axis, summing pairwise (from k = 8 on), not chunk after chunk as the kernel does
            return chosen, (mean if mean.size > 1 else None)
        if status == kernel.TIE:
            return self._ranked(self.embed(array)), None
        return None

    def _ranked(self, query: FloatArray) -> IntArray:
        """The ``k`` neighbours of an embedded query by ranking every row."""
        rows = np.arange(self.n_samples, dtype=np.intp)
        result: IntArray = rows[np.lexsort((rows, self._squared_distances(None, query)))[: self._k]]
        return result

    def _mean_chunk(self, chosen: IntArray) -> FloatArray:
        """The de-normalised mean of the normalised chunks of the rows *chosen*."""
        # ndarray.mean without its Python wrapper: the same sum, divided by the count
        mean = np.add.reduce(np.take(self._normalised_actions, chosen, axis=0), axis=0)
        np.true_divide(mean, len(chosen), out=mean)
        return self._action_normalizer.inverse_checked(mean)

    def neighbours(self, vector: Any) -> IntArray:
        """Training indices of the ``k`` neighbours of an observation vector, nearest first.

        :raises DataError: on a wrong shape or a non-finite entry.
        """
        compiled = self._compiled_query(vector)
        return self._numpy_neighbours(vector) if compiled is None else compiled[0]

    def _numpy_neighbours(self, vector: Any) -> IntArray:
        """:meth:`neighbours` by the numpy path."""
        query = self.embed(vector)
        if self._n_candidates < self.n_samples:
            candidates, tolerance = self._candidates(query)
            squared = self._squared_distances(candidates, query)
            order = np.lexsort((candidates, squared))
            # False for a NaN or infinite bound too: then every row is ranked.
            if squared[order[-1]] > squared[order[self._k - 1]] + tolerance:
                found: IntArray = candidates[order[: self._k]]
                return found
        return self._ranked(query)

    def predict(self, history: Sequence[Observation]) -> ActionChunk:
        """Return the mean chunk of the ``k`` neighbours of the single observation in *history*.

        :param history: exactly one :class:`Observation` (``To = 1``).
        :raises DataError: on a history of another length, or an observation whose vector or
            anchor does not fit the policy.
        """
        observation = latest_observation(history, self.obs_horizon)
        if observation.anchor.shape != (self.action_dim,):
            raise DataError(
                f"observation anchor must have shape ({self.action_dim},) like the actions, "
                f"got {observation.anchor.shape}"
            )
        compiled = self._compiled_query(observation.vector)
        if compiled is None:
            mean = self._mean_chunk(self._numpy_neighbours(observation.vector))
        else:
            chosen, chunk = compiled
            mean = self._mean_chunk(chosen) if chunk is None else chunk
        # an Observation's anchor is a read-only finite float64 vector, checked above
        return ActionChunk.of_checked(observation.t_obs, self._dt, observation.anchor, mean)

    def describe(self) -> dict[str, Any]:
        """The content of ``policy.json``: everything but the arrays themselves."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "policy": {
                "kind": "knn",
                "k": self._k,
                "dt": self._dt,
                "obs_horizon": self.obs_horizon,
                "pred_horizon": self.pred_horizon,
            },
            "layout": layout_to_dict(self._layout),
            "observation_normalizer": self._observation_normalizer.to_dict(),
            "action_normalizer": self._action_normalizer.to_dict(),
            "metadata": self.metadata,
            "arrays": {
                "file": ARRAYS_FILE,
                "sha256": self._sha256,
                "observations_shape": list(self._observations.shape),
                "actions_shape": list(self._actions.shape),
            },
        }

    def save(self, directory: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
        """Write the policy to *directory* (``policy.json`` + ``arrays.npz``), atomically.

        :param overwrite: replace an existing directory.
        :returns: the directory path.
        :raises ConfigError: if the directory exists and *overwrite* is false.
        """
        text = json_text(self.describe())

        def write(staging: Path) -> None:
            with (staging / ARRAYS_FILE).open("wb") as stream:
                np.savez(stream, observations=self._observations, actions=self._actions)
            (staging / POLICY_FILE).write_text(text, encoding="utf-8")

        return write_directory_atomic(directory, write, overwrite=overwrite)

    @classmethod
    def load(cls, directory: str | os.PathLike[str]) -> KNNPolicy:
        """Read a policy written by :meth:`save`.

        :raises DataError: naming the file and what is wrong with it if a file is missing,
            unreadable, of another format or version, inconsistent, or its arrays do not
            match the recorded digest.
        """
        root = Path(directory)
        policy_path = root / POLICY_FILE
        document = _read_policy_json(policy_path)
        where = str(policy_path)
        found_format = require_str(document, "format", where)
        if found_format != FORMAT:
            raise DataError(f"{where}: format must be {FORMAT!r}, found {found_format!r}")
        version = require_int(document, "version", where)
        if version != FORMAT_VERSION:
            raise DataError(
                f"{where}: version must be {FORMAT_VERSION} (the version this latsim reads), "
                f"found {version}"
            )
        params = require_mapping(document, "policy", where)
        params_where = f"{where}: policy"
        kind = require_str(params, "kind", params_where)
        if kind != "knn":
            raise DataError(f"{params_where}.kind must be 'knn', found {kind!r}")
        k = require_int(params, "k", params_where)
        dt = require_float(params, "dt", params_where)
        obs_horizon = require_int(params, "obs_horizon", params_where)
        if obs_horizon != 1:
            raise DataError(f"{params_where}.obs_horizon must be 1, found {obs_horizon}")
        pred_horizon = require_int(params, "pred_horizon", params_where)
        layout = layout_from_dict(require_mapping(document, "layout", where), f"{where}: layout")
        normalizers = [
            QuantileNormalizer.from_dict(require_mapping(document, key, where), f"{where}: {key}")
            for key in ("observation_normalizer", "action_normalizer")
        ]
        metadata = require_mapping(document, "metadata", where)
        arrays_doc = require_mapping(document, "arrays", where)
        arrays_where = f"{where}: arrays"
        arrays_file = require_str(arrays_doc, "file", arrays_where)
        if arrays_file != ARRAYS_FILE:
            raise DataError(f"{arrays_where}.file must be {ARRAYS_FILE!r}, found {arrays_file!r}")
        sha256 = require_str(arrays_doc, "sha256", arrays_where)
        shapes = {
            name: require_int_list(arrays_doc, f"{name}_shape", arrays_where)
            for name in ("observations", "actions")
        }
        arrays_path = root / ARRAYS_FILE
        arrays = _read_arrays(arrays_path)
        for name, array in arrays.items():
            if array.shape != shapes[name]:
                raise DataError(
                    f"{arrays_path}: {name} has shape {array.shape}, but {POLICY_FILE} records "
                    f"{shapes[name]}"
                )
        if arrays["actions"].shape[1] != pred_horizon:
            raise DataError(
                f"{where}: policy.pred_horizon is {pred_horizon} but the stored chunks have "
                f"Tp = {arrays['actions'].shape[1]}"
            )
        found_sha = _arrays_sha256(arrays["observations"], arrays["actions"])
        if found_sha != sha256:
            raise DataError(
                f"{arrays_path}: content SHA-256 is {found_sha}, but {POLICY_FILE} records "
                f"{sha256}; the arrays were changed or belong to another policy"
            )
        try:
            return cls(
                arrays["observations"],
                arrays["actions"],
                layout,
                normalizers[0],
                normalizers[1],
                k=k,
                dt=dt,
                metadata=metadata,
            )
        except (ConfigError, DataError) as exc:
            raise DataError(f"{root}: the stored policy is inconsistent: {exc}") from exc

    def __repr__(self) -> str:
        return (
            f"KNNPolicy(k={self._k}, To={self.obs_horizon}, Tp={self.pred_horizon}, "
            f"dt={self._dt}, N={self.n_samples}, n={self.observation_dim}, d={self.action_dim})"
        )


def _read_policy_json(path: Path) -> Mapping[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(
            f"{path}: missing; expected the policy description written by KNNPolicy.save"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot be read as UTF-8 text ({exc})") from exc
    try:
        document = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(document, dict):
        raise DataError(f"{path}: must hold a JSON object, found {type(document).__name__}")
    return document


def _read_arrays(path: Path) -> dict[str, FloatArray]:
    wanted = ("observations", "actions")
    try:
        archive = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DataError(
            f"{path}: missing; expected the training arrays written by KNNPolicy.save"
        ) from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise DataError(f"{path}: not a readable .npz archive ({exc})") from exc
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise DataError(f"{path}: must be an .npz archive of named arrays, found a single array")
    with archive:
        present = list(archive.files)
        missing = [name for name in wanted if name not in present]
        if missing:
            raise DataError(f"{path}: missing array(s) {missing}; found {present}")
        try:
            arrays: dict[str, FloatArray] = {name: archive[name] for name in wanted}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise DataError(f"{path}: an array cannot be read ({exc})") from exc
    for name, array in arrays.items():
        if array.dtype != np.float64:
            raise DataError(f"{path}: {name} must be float64, found {array.dtype}")
    return arrays
