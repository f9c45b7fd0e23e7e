"""Behavioural cloning of the dog (thesis chapter 3): a scikit-learn policy, and DAgger on top.

:class:`BCPolicy` maps an encoded state (:mod:`dogsim.encodings`) to one of the eight directions
with a scikit-learn :class:`~sklearn.pipeline.Pipeline` of a :class:`~sklearn.preprocessing.StandardScaler`
and an :class:`~sklearn.neural_network.MLPClassifier` with the thesis's network (section 3.2.1:
hidden layers of 256, 256 and 64 rectified linear units, Adam, learning rate 1e-3). It is an
observation policy for :func:`dogsim.runner.run` and :func:`dogsim.evaluate.evaluate`: every
step one :meth:`BCPolicy.act` call chooses the actions of all running episodes.

:func:`dagger` trains "against the simulator" (Ross, Gordon and Bagnell 2011): the learner drives
the dog in an environment with ``n_sheep`` sheep, the heuristic labels the states the learner
visits (:func:`dogsim.demos.label_states`), the labelled states are added to the data, and the
policy is refitted, for a number of rounds.

:class:`CloningRecipe` is one cloned dog as settings (demonstrations, network, epochs, DAgger
rounds) that :meth:`~CloningRecipe.train` turns into the trained policy, and
:func:`training_epochs` the epochs of an epoch schedule over the number of demonstrations.

How well the clones herd, against the number of demonstrations and on other flock sizes, is
measured by ``python -m studies.bc_learning_curve`` and ``python -m studies.bc_generalisation``
(``docs/studies/bc_learning_curve.md`` and ``docs/studies/bc_generalisation.md``).

>>> from dogsim.demos import collect_demonstrations
>>> demos = collect_demonstrations(n_sheep=10, n_episodes=3, seed=0, max_steps=60)
>>> policy = BCPolicy(max_iter=2, random_state=0).fit(demos)
>>> policy.act(demos.observations[:4]).shape
(4,)
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.exceptions import NotFittedError
from sklearn.neural_network import MLPClassifier
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler

from dogsim._network import ACTIVATIONS, Network, train_epoch
from dogsim._typing import Actions, IntArray, Observations
from dogsim.demos import STOPPED_CHOICES, Demonstrations, collect_demonstrations, label_states
from dogsim.encodings import get_encoding
from dogsim.env import SETUPS, HerdingConfig, HerdingState
from forcefit.validation import (
    Check,
    non_negative_int,
    non_negative_number,
    number,
    one_of,
    optional,
    positive_int,
    positive_number,
    probability,
    sequence_of,
)

#: the eight classes: indices into :data:`dogsim.env.ACTION_VECTORS`
CLASSES: IntArray = np.arange(8)
#: what :meth:`BCPolicy.save` writes, and :meth:`BCPolicy.load` checks
SAVE_FORMAT = "dogsim.bc.BCPolicy"
#: the version of that format (bumped when a saved policy could no longer be read correctly)
SAVE_FORMAT_VERSION = 1

_DTYPES = {"float32": np.float32, "float64": np.float64}
#: who runs the epochs of :meth:`BCPolicy.fit` (``BCPolicy.trainer``): the numpy loop of
#: ``dogsim._network`` or the estimator's own ``MLPClassifier.partial_fit`` (the reference)
TRAINERS = ("numpy", "sklearn")
#: Adam's step-size schedules over the epochs of a fit (``BCPolicy.lr_schedule``)
LR_SCHEDULES = ("constant", "linear")

#: the training of :class:`BCPolicy` when ``max_iter``, ``learning_rate_init`` or ``lr_schedule``
#: is None, per encoding: the thesis encoding 80 epochs, the relative one 20, both at a constant
#: step of 1e-3. (Trainings of the thesis encoding with a third of the computation, 25 epochs
#: with the step falling linearly from 3e-3, larger or smaller batches, or early stopping on
#: held-out episodes, herded 14-26 points worse at 25 sheep on paired episodes; the
#: measurements are on ``docs/studies/performance.md``.)
DEFAULT_TRAINING: dict[str, dict[str, Any]] = {
    "thesis": {"epochs": 80, "learning_rate_init": 1e-3, "lr_schedule": "constant"},
    "relative": {"epochs": 20, "learning_rate_init": 1e-3, "lr_schedule": "constant"},
}
#: training epochs when ``max_iter`` is None, per encoding (see :class:`BCPolicy`)
DEFAULT_EPOCHS: dict[str, int] = {name: t["epochs"] for name, t in DEFAULT_TRAINING.items()}


def default_epochs(encoding: str | Any) -> int:
    """Epochs that :class:`BCPolicy` trains with ``max_iter=None`` for ``encoding`` (80 if not listed)."""
    return DEFAULT_EPOCHS.get(get_encoding(encoding).name, 80)


def _default_training(encoding: str | Any, name: str, value: Any) -> Any:
    """``value``, or the encoding's :data:`DEFAULT_TRAINING` entry ``name`` when it is None."""
    if value is not None:
        return value
    fallback = {"learning_rate_init": 1e-3, "lr_schedule": "constant"}
    return DEFAULT_TRAINING.get(get_encoding(encoding).name, {}).get(name, fallback[name])


_BLAS_PRIMED = False


def _prime_blas() -> None:
    """One 512 x 512 matrix product, once per process, before the network's many small ones.

    Single-threaded OpenBLAS trains the network far more slowly when its minibatch products are
    the process's first matrix products; one product of this size first avoids that (it
    apparently settles the library's working buffers, which the small products never do). The
    measurements are on the performance study's page (``docs/studies/performance.md``).
    """
    global _BLAS_PRIMED
    if not _BLAS_PRIMED:
        block = np.ones((512, 512), dtype=np.float32)
        block @ block
        _BLAS_PRIMED = True


#: a network's hidden layers, widest first (``BCPolicy.hidden_layer_sizes``)
_layer_sizes = sequence_of(positive_int)
#: a fraction held out for early stopping
_fraction = number(0, 1, low_open=True, high_open=True)
#: DAgger's probability that the expert drives: one for every round, or one per round
_betas = Check(
    "a probability in [0, 1] or a sequence of them, one per round",
    lambda v: probability.accepts(v) or sequence_of(probability, empty=True).accepts(v),
)


class BCPolicy(ClassifierMixin, BaseEstimator):
    """A dog that imitates an expert: encoded state -> one of the eight directions.

    The model is ``Pipeline([("scale", StandardScaler()), ("mlp", MLPClassifier(...))])``
    (:attr:`pipeline_`). It is trained on hard labels, the expert's snapped actions. For a one-hot
    target ``a_t`` the thesis's loss (eq. 3.1), ``KL(a_t, â_t) = sum_i a_t(i) log(a_t(i) / â_t(i))``,
    reduces to ``-log â_t(k)`` for the expert's action k (the terms with ``a_t(i) = 0`` vanish and
    ``1 log 1 = 0``): the cross-entropy, which is exactly the log-loss that
    :class:`~sklearn.neural_network.MLPClassifier` minimises (plus its small L2 term ``alpha``).

    Training runs epoch by epoch with the eight classes fixed, so that a class absent from a small
    data set is still a class of the policy, DAgger can continue from the current weights and
    Adam's moments (``warm_start``), and early stopping can hold out whole episodes. The epochs are
    those of ``MLPClassifier(solver="adam")`` (the same initial weights' distribution, loss,
    L2 term and Adam), run by a numpy loop over one flat float32 buffer (``dogsim._network``),
    which takes 1.3 to 1.8 times less CPU time than the estimator's own ``partial_fit``; the
    pipeline's network predicts with the trained weights.

    Parameters
    ----------
    encoding : {"thesis", "relative"}, default "thesis"
        What the policy observes (:data:`dogsim.encodings.ENCODINGS`); :meth:`observe` applies it.
    hidden_layer_sizes : tuple of int, default (256, 256, 64)
    activation : {"relu", "tanh", "logistic", "identity"}, default "relu"
    solver : {"adam"}, default "adam"
    alpha : float, default 1e-4
        L2 penalty of the network.
    batch_size : int, default 200
        Minibatch size (at most the number of training samples).
    learning_rate_init : float or None, default None
        Adam's step size; None: the encoding's :data:`DEFAULT_TRAINING` (1e-3 for both).
    lr_schedule : {"constant", "linear"} or None, default None
        Adam's step size over the epochs of one :meth:`fit`: ``learning_rate_init`` throughout,
        or falling linearly from it, ``learning_rate_init * (1 - e / E)`` in epoch e of E; None:
        the encoding's (constant for both).
    max_iter : int or None, default None
        Epochs (passes over the data); None: :data:`DEFAULT_EPOCHS` of the encoding, 80 for
        ``"thesis"`` and 20 for ``"relative"`` (the thesis's absolute coordinates are slower to
        learn; the success rates that chose these numbers are in
        ``docs/studies/bc_learning_curve.md`` and ``docs/studies/performance.md``).
    early_stopping : bool, default False
        Hold out ``validation_fraction`` of the *episodes* (not of the correlated samples), stop
        when their accuracy has not improved by ``tol`` for ``n_iter_no_change`` epochs, and keep
        the weights of the best epoch.
    validation_fraction : float, default 0.1
    n_iter_no_change : int, default 5
    tol : float, default 1e-4
    warm_start : bool, default False
        A further :meth:`fit` continues from the current scaler and weights (``max_iter`` more
        epochs) instead of starting afresh.
    dtype : {"float32", "float64"}, default "float32"
        Precision of the network; float32 trains faster.
    trainer : {"numpy", "sklearn"}, default "numpy"
        Who runs the epochs (:data:`TRAINERS`): the numpy loop (``dogsim._network``), or
        ``MLPClassifier.partial_fit`` itself, the reference (the same steps, slower). Adam's
        moments carry over a warm start within one trainer.
    random_state : int or None, default None
        Seeds the initial weights, the order of the samples and the validation split.
    verbose : bool, default False
        Print the loss after every epoch.

    Attributes
    ----------
    pipeline_ : Pipeline
    classes_ : ndarray of int, shape (8,)
    n_features_in_ : int
    n_iter_ : int
        Epochs run in total.
    loss_curve_ : list of float
        Training log-loss of every epoch (mean over its minibatches, as scikit-learn reports it).
    learning_rate_ : float
        Adam's step size in the last epoch.
    validation_scores_ : list of float
        Held-out accuracy after every epoch (early stopping only).
    n_samples_fit_ : int
    fit_seconds_ : float
        Wall-clock time of the last :meth:`fit`.
    """

    def __init__(
        self,
        encoding: str = "thesis",
        hidden_layer_sizes: tuple[int, ...] = (256, 256, 64),
        activation: str = "relu",
        solver: str = "adam",
        alpha: float = 1e-4,
        batch_size: int = 200,
        learning_rate_init: float | None = None,
        lr_schedule: str | None = None,
        max_iter: int | None = None,
        early_stopping: bool = False,
        validation_fraction: float = 0.1,
        n_iter_no_change: int = 5,
        tol: float = 1e-4,
        warm_start: bool = False,
        dtype: str = "float32",
        trainer: str = "numpy",
        random_state: int | None = None,
        verbose: bool = False,
    ) -> None:
        self.encoding = encoding
        self.hidden_layer_sizes = hidden_layer_sizes
        self.activation = activation
        self.solver = solver
        self.alpha = alpha
        self.batch_size = batch_size
        self.learning_rate_init = learning_rate_init
        self.lr_schedule = lr_schedule
        self.max_iter = max_iter
        self.early_stopping = early_stopping
        self.validation_fraction = validation_fraction
        self.n_iter_no_change = n_iter_no_change
        self.tol = tol
        self.warm_start = warm_start
        self.dtype = dtype
        self.trainer = trainer
        self.random_state = random_state
        self.verbose = verbose

    # -- validation -----------------------------------------------------------------------------
    def _check_params(self) -> None:
        get_encoding(self.encoding)
        _layer_sizes(self.hidden_layer_sizes, "hidden_layer_sizes")
        one_of(("adam",))(self.solver, "solver")
        one_of(ACTIVATIONS)(self.activation, "activation")
        non_negative_number(self.alpha, "alpha")
        positive_int(self.batch_size, "batch_size")
        optional(positive_number)(self.learning_rate_init, "learning_rate_init")
        optional(one_of(LR_SCHEDULES))(self.lr_schedule, "lr_schedule")
        if self.max_iter is not None:
            positive_int(self.max_iter, "max_iter")
        positive_int(self.n_iter_no_change, "n_iter_no_change")
        non_negative_number(self.tol, "tol")
        _fraction(self.validation_fraction, "validation_fraction")
        one_of(TRAINERS)(self.trainer, "trainer")
        if self.dtype not in _DTYPES:
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")
        if self.random_state is not None:
            non_negative_int(self.random_state, "random_state")

    def _check_observations(self, X: Any, name: str = "X") -> np.ndarray:
        width = get_encoding(self.encoding).n_features
        try:
            X = np.asarray(X, dtype=_DTYPES[self.dtype])
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a numeric array of shape (n_samples, {width})") from None
        if X.ndim != 2 or X.shape[1] != width:
            raise ValueError(
                f"{name} must have shape (n_samples, {width}) for the {self.encoding!r} encoding, got {X.shape}"
            )
        if not np.isfinite(X).all():
            raise ValueError(f"{name} must be finite")
        return X

    def _check_fitted(self) -> None:
        if not hasattr(self, "pipeline_"):
            raise NotFittedError(
                f"this {type(self).__name__} is not fitted yet; call fit(demonstrations) first"
            )

    # -- training ---------------------------------------------------------------------------
    def fit(self, X: Demonstrations | Observations, y: Actions | None = None, groups: IntArray | None = None) -> BCPolicy:
        """Train on demonstrations.

        Parameters
        ----------
        X : Demonstrations, or ndarray of shape (n_samples, n_features)
            Labelled states in this policy's encoding (:func:`dogsim.demos.collect_demonstrations`),
            or their observations.
        y : ndarray of int, shape (n_samples,), optional
            The expert's actions in 0..7 (taken from ``X`` when it is a :class:`Demonstrations`).
        groups : ndarray of int, shape (n_samples,), optional
            Episode of every sample, for the early-stopping split (from ``X`` when it is a
            :class:`Demonstrations`; else each sample is its own group).

        Returns
        -------
        self
        """
        started = time.perf_counter()
        self._check_params()
        _prime_blas()
        if isinstance(X, Demonstrations):
            if y is not None:
                raise ValueError("y must be None when X is a Demonstrations (the actions come with it)")
            if X.encoding != get_encoding(self.encoding).name:
                raise ValueError(
                    f"the demonstrations are encoded with {X.encoding!r} but the policy's encoding is "
                    f"{self.encoding!r}; collect them with encoding={self.encoding!r}"
                )
            X, y, groups = X.observations, X.actions, X.groups
        elif y is None:
            raise ValueError("y is required when X is an array of observations")
        X = self._check_observations(X)
        y = np.asarray(y)
        if y.shape != (X.shape[0],):
            raise ValueError(f"y must have shape ({X.shape[0]},) like X, got {y.shape}")
        if X.shape[0] == 0:
            raise ValueError("the demonstrations must hold at least one sample, got 0")
        if not np.issubdtype(y.dtype, np.integer) or y.min() < 0 or y.max() > 7:
            raise ValueError("y must hold integer actions in 0..7")
        groups = np.arange(X.shape[0]) if groups is None else np.asarray(groups)
        if groups.shape != y.shape:
            raise ValueError(f"groups must have shape {y.shape}, got {groups.shape}")

        continuing = bool(self.warm_start) and hasattr(self, "pipeline_")
        if continuing and self.n_features_in_ != X.shape[1]:
            raise ValueError(f"X has {X.shape[1]} features, the fitted policy {self.n_features_in_}")
        if not continuing:
            seed = self.random_state
            self._rng = np.random.RandomState(seed if seed is not None else np.random.SeedSequence().entropy % 2**32)
            scaler = StandardScaler().fit(X)
            sizes = (X.shape[1], *(int(s) for s in self.hidden_layer_sizes), CLASSES.size)
            self._network = Network.glorot(sizes, self._rng, self.activation, _DTYPES[self.dtype])
            network = MLPClassifier(
                hidden_layer_sizes=tuple(int(s) for s in self.hidden_layer_sizes),
                activation=self.activation,
                solver=self.solver,
                alpha=float(self.alpha),
                batch_size=int(self.batch_size),
                max_iter=1,
                random_state=0,
            )
            # the estimator's own attributes (classes, layers, output activation) from one step on
            # two samples; its weights are then replaced by the network's (dogsim._network trains them)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "batch_size larger than sample size"
                network.partial_fit(self._check_observations(np.zeros((2, X.shape[1]))), np.array([0, 1]),
                                    classes=CLASSES)
            network.coefs_, network.intercepts_ = self._network.coefs, self._network.intercepts
            self.pipeline_ = Pipeline([("scale", scaler), ("mlp", network)])
            self.classes_ = CLASSES.copy()
            self.n_features_in_ = X.shape[1]
            self.n_iter_ = 0
            self.loss_curve_: list[float] = []
            self.validation_scores_: list[float] = []
        scaled = self.pipeline_["scale"].transform(X).astype(_DTYPES[self.dtype], copy=False)
        network = self.pipeline_["mlp"]
        if getattr(self, "_network", None) is None:  # a policy saved before dogsim._network trained it
            self._network = Network.empty([c.shape[0] for c in network.coefs_] + [CLASSES.size], _DTYPES[self.dtype])
            self._network.set_weights(network.coefs_, network.intercepts_)
        net = self._network
        network.coefs_, network.intercepts_ = net.coefs, net.intercepts  # views (a loaded policy holds copies)
        if self.trainer == "sklearn" and not continuing and hasattr(network, "_optimizer"):
            del network._optimizer  # a fresh Adam on these weights at the first partial_fit

        train = np.ones(X.shape[0], dtype=bool)
        if self.early_stopping:
            unique = np.unique(groups)
            if unique.size < 2:
                raise ValueError(f"early stopping needs demonstrations of at least 2 episodes, got {unique.size}")
            n_held = min(unique.size - 1, max(1, int(round(float(self.validation_fraction) * unique.size))))
            held = self._rng.choice(unique, size=n_held, replace=False)
            train = ~np.isin(groups, held)
        X_train, y_train = (scaled, y) if train.all() else (scaled[train], y[train])
        X_held, y_held = scaled[~train], y[~train]
        batch_size = min(int(self.batch_size), int(y_train.size))
        best_score, best_weights, stale = -math.inf, None, 0
        epochs = default_epochs(self.encoding) if self.max_iter is None else int(self.max_iter)
        step = float(_default_training(self.encoding, "learning_rate_init", self.learning_rate_init))
        falling = _default_training(self.encoding, "lr_schedule", self.lr_schedule) == "linear"
        for e in range(epochs):
            self.learning_rate_ = step * (1.0 - e / epochs) if falling else step
            if self.trainer == "numpy":
                loss = train_epoch(net, X_train, y_train, batch_size, self.learning_rate_, float(self.alpha),
                                   self._rng, self.activation)
            else:  # the estimator's own epoch, in place on the same weights (the reference)
                network.set_params(batch_size=batch_size, alpha=float(self.alpha), random_state=self._rng,
                                   learning_rate_init=self.learning_rate_, shuffle=True)
                if getattr(network, "_optimizer", None) is not None:
                    network._optimizer.learning_rate_init = self.learning_rate_
                network.partial_fit(X_train, y_train, classes=CLASSES)
                loss = float(network.loss_)
            self.n_iter_ += 1
            self.loss_curve_.append(loss)
            message = f"epoch {self.n_iter_}: log-loss {loss:.4f}"
            if self.early_stopping:
                score = float(network.score(X_held, y_held))
                self.validation_scores_.append(score)
                message += f", held-out accuracy {score:.4f}"
                if score > best_score + float(self.tol):
                    best_score, stale = score, 0
                    best_weights = net.theta.copy()
                else:
                    stale += 1
            if self.verbose:
                print(f"[BCPolicy] {message}", file=sys.stderr, flush=True)
            if self.early_stopping and stale >= int(self.n_iter_no_change):
                break
        if best_weights is not None:
            net.theta[...] = best_weights
            self.best_validation_score_ = best_score
        self.n_samples_fit_ = int(X.shape[0])
        self.fit_seconds_ = time.perf_counter() - started
        return self

    # -- acting -----------------------------------------------------------------------------
    def observe(self, state: HerdingState) -> Observations:
        """The policy's encoding of every episode of ``state``, shape (n_episodes, n_features)."""
        return get_encoding(self.encoding)(state)

    def _proba(self, X: Any, name: str) -> np.ndarray:
        self._check_fitted()
        X = self._check_observations(X, name)
        _prime_blas()
        return np.asarray(self.pipeline_.predict_proba(X), dtype=float)

    def predict_proba(self, X: Observations) -> np.ndarray:
        """Probability of each of the eight actions, shape (n_samples, 8)."""
        return self._proba(X, "X")

    def predict(self, X: Observations) -> Actions:
        """The most probable action of each sample, shape (n_samples,) (ties to the lower index)."""
        return np.argmax(self._proba(X, "X"), axis=1).astype(np.intp)

    def act(self, observations: Observations) -> Actions:
        """Actions for a batch of observations (one network call for all of them), shape (n_episodes,)."""
        return np.argmax(self._proba(observations, "observations"), axis=1).astype(np.intp)

    def __call__(self, observations: Observations) -> Actions:
        return self.act(observations)

    # -- persistence ------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the fitted policy with joblib (with a format tag and the library versions).

        Returns
        -------
        Path
            ``path``.
        """
        import joblib
        import sklearn

        import dogsim

        self._check_fitted()
        path = Path(path)
        payload = {
            "format": SAVE_FORMAT,
            "format_version": SAVE_FORMAT_VERSION,
            "dogsim_version": dogsim.__version__,
            "sklearn_version": sklearn.__version__,
            "policy": self,
        }
        joblib.dump(payload, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> BCPolicy:
        """Read a policy written by :meth:`save`; raise ``ValueError`` for any other file."""
        import joblib

        text = os.fspath(path)
        if not os.path.isfile(text):
            raise FileNotFoundError(f"no saved policy at {text!r}")
        try:
            payload = joblib.load(text)
        except Exception as error:  # pickle raises many kinds of errors on a foreign file
            raise ValueError(f"{text!r} is not a saved BCPolicy (joblib could not read it: {error})") from None
        return cls.from_payload(payload, text)

    @classmethod
    def from_payload(cls, payload: Any, source: str = "the payload") -> BCPolicy:
        """The policy inside what :meth:`save` wrote (checked: format, version, type)."""
        if not isinstance(payload, dict) or payload.get("format") != SAVE_FORMAT:
            raise ValueError(f"{source!r} is not a saved BCPolicy (no {SAVE_FORMAT!r} format tag)")
        version = payload.get("format_version")
        if version != SAVE_FORMAT_VERSION:
            raise ValueError(
                f"{source!r} was saved in BCPolicy format version {version!r}; this dogsim reads version "
                f"{SAVE_FORMAT_VERSION}: train the policy again"
            )
        policy = payload.get("policy")
        if not isinstance(policy, cls):
            raise ValueError(f"{source!r} does not hold a BCPolicy, got {type(policy).__name__}")
        policy._check_fitted()
        return policy


# -- DAgger -------------------------------------------------------------------------------------


@dataclass
class DAggerResult:
    """Outcome of :func:`dagger` (and of :meth:`CloningRecipe.train`).

    Attributes
    ----------
    policy : BCPolicy
        The policy after the last round.
    demonstrations : Demonstrations
        Everything it was trained on: the expert's demonstrations (round 0) and the states
        of each round, labelled by the expert.
    history : list of dict
        Per round: ``round``, ``beta``, ``n_sheep``, ``episodes`` (first, last), ``success_rate``
        of the dog that drove (learner, mixed with the expert with probability beta),
        ``new_samples``, ``n_samples``, ``epochs``, ``seconds``.
    """

    policy: BCPolicy
    demonstrations: Demonstrations
    history: list[dict[str, Any]] = field(default_factory=list)


def _beta_schedule(beta: float | Sequence[float], rounds: int) -> list[float]:
    _betas(beta, "beta")
    if probability.accepts(beta):
        return [probability(beta, "beta")] * rounds
    values = [float(b) for b in beta]  # type: ignore[union-attr]
    if len(values) != rounds:
        raise ValueError(f"beta must hold one value per round ({rounds}), got {len(values)}")
    return values


def dagger(
    policy: BCPolicy,
    demonstrations: Demonstrations,
    *,
    rounds: int = 4,
    n_sheep: int | None = None,
    episodes_per_round: int = 40,
    epochs: int = 5,
    seed: int = 0,
    beta: float | Sequence[float] = 0.0,
    expert: Any = None,
    stopped: str = "keep",
    config: HerdingConfig | None = None,
    max_steps: int | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    start_episode: int | None = None,
) -> DAggerResult:
    """DAgger: the learner drives, the expert labels what it sees, aggregate, refit; ``rounds`` times.

    Round 0 is plain behavioural cloning on ``demonstrations`` (skipped when ``policy`` is fitted
    already). In round r = 1..rounds the current policy drives the dog for ``episodes_per_round``
    episodes with ``n_sheep`` sheep; with probability ``beta`` (per episode and step) the expert's
    move is made instead (Ross et al.'s mixing; the default 0 is their recommended
    ``beta_r = [r = 0]``: the expert only through its demonstrations). Every visited state is
    labelled with the expert's action and added to the data, and the policy is trained
    ``epochs`` more epochs on all of it, from its current weights (warm start; the input scaling
    stays the one fitted in round 0).

    The episodes of round r are episodes ``start + (r - 1) E .. start + r E - 1`` of ``seed``,
    with E = ``episodes_per_round`` and ``start`` one past the largest episode index of
    ``demonstrations`` with that seed: never the demonstrations' own, and never an evaluation's
    when evaluation uses another seed.

    Parameters
    ----------
    policy : BCPolicy
    demonstrations : Demonstrations
        The expert's, in the policy's encoding.
    rounds : int, default 4
    n_sheep : int, optional
        Flock size of the learner's environment (N_train); default the demonstrations' flock
        size (which must then be a single one).
    episodes_per_round : int, default 40
    epochs : int, default 5
        Training epochs after each round.
    seed : int, default 0
    beta : float or sequence of float, default 0.0
        Mixing probability, one value for every round or one per round.
    expert : controller, optional
        Default :class:`~dogsim.shepherd.HeuristicDog`.
    stopped : {"keep", "skip"}, default "keep"
        As in :func:`dogsim.demos.collect_demonstrations`.
    config : HerdingConfig, optional
    max_steps : int, optional
        Default the configuration's ``max_steps``.
    progress : callable, optional
        Called with each round's history entry.
    start_episode : int, optional
        The first episode index of round 1 (default: one past the demonstrations' largest
        with ``seed``).

    Returns
    -------
    DAggerResult
    """
    if not isinstance(policy, BCPolicy):
        raise TypeError(f"policy must be a BCPolicy, got {type(policy).__name__}")
    if not isinstance(demonstrations, Demonstrations):
        raise TypeError(f"demonstrations must be a Demonstrations, got {type(demonstrations).__name__}")
    rounds = non_negative_int(rounds, "rounds")
    episodes_per_round = positive_int(episodes_per_round, "episodes_per_round")
    epochs = positive_int(epochs, "epochs")
    seed = non_negative_int(seed, "seed")
    betas = _beta_schedule(beta, rounds)
    if n_sheep is None:
        sizes = sorted(set(demonstrations.n_sheep.tolist()))
        if len(sizes) != 1:
            raise ValueError(f"n_sheep must be given when the demonstrations have several flock sizes, got {sizes}")
        n_sheep = sizes[0]
    n_sheep = positive_int(n_sheep, "n_sheep")
    history: list[dict[str, Any]] = []
    if not hasattr(policy, "pipeline_"):
        policy.fit(demonstrations)
        history.append(
            {"round": 0, "beta": 1.0, "n_sheep": sorted(set(demonstrations.n_sheep.tolist())),
             "episodes": None, "success_rate": None, "new_samples": len(demonstrations),
             "n_samples": len(demonstrations), "epochs": policy.n_iter_, "seconds": policy.fit_seconds_}
        )
        if progress is not None:
            progress(history[-1])
    own = demonstrations.episode[demonstrations.seed == seed]
    start = int(own.max()) + 1 if own.size else 0
    if start_episode is not None:
        start = non_negative_int(start_episode, "start_episode")
    data = demonstrations
    warm = policy.get_params()["warm_start"], policy.get_params()["max_iter"]
    try:
        policy.set_params(warm_start=True, max_iter=epochs)
        for r in range(1, rounds + 1):
            began = time.perf_counter()
            first = start + (r - 1) * episodes_per_round
            visited, result = label_states(
                policy,
                n_sheep,
                seed=seed,
                encoding=policy.encoding,
                episodes=range(first, first + episodes_per_round),
                expert=expert,
                beta=betas[r - 1],
                stopped=stopped,
                config=config,
                max_steps=max_steps,
                round=r,
            )
            data = data + visited
            policy.fit(data)
            history.append(
                {
                    "round": r,
                    "beta": betas[r - 1],
                    "n_sheep": n_sheep,
                    "episodes": [first, first + episodes_per_round - 1],
                    "success_rate": float(result.success.mean()),
                    "new_samples": len(visited),
                    "n_samples": len(data),
                    "epochs": epochs,
                    "seconds": time.perf_counter() - began,
                }
            )
            if progress is not None:
                progress(history[-1])
    finally:
        policy.set_params(warm_start=warm[0], max_iter=warm[1])
    return DAggerResult(policy, data, history)



# -- epoch schedules and training recipes ------------------------------------------------------


def setup_config(setup: str, decisions: int = 500) -> HerdingConfig:
    """The named setup (:meth:`dogsim.env.HerdingConfig.named`) with at most ``decisions`` actions.

    ``max_steps`` becomes ``decisions * action_repeat``: 500 actions are 500 steps in chapter 2
    and 1,500 in chapter 3.

    >>> setup_config("chapter3").max_steps, setup_config("chapter2", 40).max_steps
    (1500, 40)
    """
    config = HerdingConfig.named(setup)
    return config.replace(max_steps=positive_int(decisions, "decisions") * config.action_repeat)


#: the epoch schedules of :func:`training_epochs`
SCHEDULES = ("fixed", "equal_updates")


def training_epochs(
    n_demos: int,
    encoding: str = "thesis",
    *,
    epochs: int | None = None,
    schedule: str = "fixed",
    reference_demos: int = 40,
) -> int:
    """Epochs of plain cloning on ``n_demos`` demonstration episodes under an epoch schedule.

    With E = ``epochs`` (None: :func:`default_epochs` of ``encoding``), ``"fixed"`` trains E
    epochs whatever ``n_demos`` (fewer demonstrations are then also fewer gradient updates), and
    ``"equal_updates"`` ``max(E, ceil(E * reference_demos / n_demos))``, so that a policy trained
    on fewer than ``reference_demos`` episodes gets at least the gradient updates of one trained
    on ``reference_demos`` (a curve over ``n_demos`` then measures the data alone).

    Parameters
    ----------
    n_demos : int
        Demonstration episodes.
    encoding : str, default "thesis"
    epochs : int, optional
    schedule : {"fixed", "equal_updates"}, default "fixed"
    reference_demos : int, default 40

    Returns
    -------
    int

    Examples
    --------
    >>> training_epochs(5, "relative"), training_epochs(5, "relative", schedule="equal_updates")
    (20, 160)
    >>> training_epochs(125, "thesis", schedule="equal_updates")
    80
    """
    n_demos = positive_int(n_demos, "n_demos")
    reference_demos = positive_int(reference_demos, "reference_demos")
    base = default_epochs(encoding) if epochs is None else positive_int(epochs, "epochs")
    one_of(SCHEDULES)(schedule, "schedule")
    if schedule == "fixed":
        return base
    return max(base, math.ceil(base * reference_demos / n_demos))


@dataclass(frozen=True)
class CloningRecipe:
    """How to train one cloned dog from the heuristic's demonstrations; the same recipe, the same dog.

    Plain behavioural cloning: the heuristic demonstrates episodes 0..``n_demos``-1 of ``seed``
    with ``n_sheep`` sheep (:func:`dogsim.demos.collect_demonstrations`, with ``stopped`` and
    ``max_steps``), and a :class:`BCPolicy` of ``encoding`` and ``hidden_layer_sizes`` is trained
    on them for ``epochs`` epochs (None: :func:`default_epochs`), seeded with ``seed``. With
    ``dagger_rounds`` > 0 that policy then goes on with :func:`dagger`: ``dagger_rounds`` rounds
    of ``dagger_episodes`` episodes with ``dagger_sheep`` sheep (None: ``n_sheep``), trained
    ``dagger_epochs`` more epochs after each round.

    Parameters
    ----------
    encoding : {"thesis", "relative"}, default "thesis"
    n_sheep : int, default 25
        Flock size of the demonstrations.
    n_demos : int, default 125
    seed : int, default 0
        Demonstrations, DAgger episodes and network initialisation.
    epochs : int, optional
        Epochs of plain cloning (:func:`training_epochs` gives those of a schedule).
    hidden_layer_sizes : tuple of int, default (256, 256, 64)
    stopped : {"keep", "skip"}, default "keep"
        The states where the expert stands still (:func:`dogsim.demos.collect_demonstrations`).
    max_steps : int, default 500
        Time limit of the demonstrations and of the DAgger episodes.
    dagger_rounds : int, default 0
        0: plain cloning only.
    dagger_sheep : int, optional
        Flock size of the learner's DAgger episodes (N_train).
    dagger_episodes : int, default 40
    dagger_epochs : int, default 5
    setup : {"chapter2", "chapter3"}, default "chapter2"
        The task (:meth:`dogsim.env.HerdingConfig.named`); ``max_steps`` counts its decisions
        (actions), so 500 is the thesis's 500 actions in either (1,500 simulator steps in
        chapter 3, where an action lasts 3).
    vision_radius : float or None, default None
        The demonstrator's and the learner's vision radius
        (:attr:`dogsim.env.HerdingConfig.vision_radius`): the heuristic that demonstrates sees only
        the sheep within it, and so does the policy (its encoding is computed from what the dog
        sees); None: full vision.

    Examples
    --------
    >>> recipe = CloningRecipe(n_sheep=10, n_demos=3, epochs=2, max_steps=60, dagger_rounds=1,
    ...                        dagger_episodes=2, dagger_epochs=1)
    >>> trained = recipe.train()
    >>> [entry["round"] for entry in trained.history], trained.policy.n_iter_
    ([1], 3)
    >>> recipe.plain == CloningRecipe(n_sheep=10, n_demos=3, epochs=2, max_steps=60)
    True
    """

    encoding: str = "thesis"
    n_sheep: int = 25
    n_demos: int = 125
    seed: int = 0
    epochs: int | None = None
    hidden_layer_sizes: tuple[int, ...] = (256, 256, 64)
    stopped: str = "keep"
    max_steps: int = 500
    dagger_rounds: int = 0
    dagger_sheep: int | None = None
    dagger_episodes: int = 40
    dagger_epochs: int = 5
    setup: str = "chapter2"
    vision_radius: float | None = None

    def __post_init__(self) -> None:
        get_encoding(self.encoding)
        for name in ("n_sheep", "n_demos", "max_steps", "dagger_episodes", "dagger_epochs"):
            positive_int(getattr(self, name), name)
        non_negative_int(self.seed, "seed")
        non_negative_int(self.dagger_rounds, "dagger_rounds")
        for name in ("epochs", "dagger_sheep"):
            optional(positive_int)(getattr(self, name), name)
        one_of(STOPPED_CHOICES)(self.stopped, "stopped")
        one_of(SETUPS)(self.setup, "setup")
        object.__setattr__(self, "vision_radius", optional(positive_number)(self.vision_radius, "vision_radius"))
        object.__setattr__(self, "hidden_layer_sizes", _layer_sizes(self.hidden_layer_sizes, "hidden_layer_sizes"))

    def config(self) -> HerdingConfig:
        """The task of the demonstrations and DAgger episodes: the setup, ``max_steps`` decisions long,
        with ``vision_radius``."""
        config = setup_config(self.setup, self.max_steps)
        return config if self.vision_radius is None else config.replace(vision_radius=self.vision_radius)

    @property
    def plain(self) -> CloningRecipe:
        """The plain-cloning stage of this recipe (itself when it has no DAgger rounds)."""
        return replace(self, dagger_rounds=0, dagger_sheep=None, dagger_episodes=40, dagger_epochs=5)

    def demonstrations(self) -> Demonstrations:
        """The heuristic's demonstrations the policy is trained on (in its encoding)."""
        return collect_demonstrations(
            self.n_sheep, self.n_demos, self.seed, encoding=self.encoding, stopped=self.stopped,
            config=self.config(),
        )

    def policy(self) -> BCPolicy:
        """The untrained policy of the plain stage."""
        return BCPolicy(encoding=self.encoding, hidden_layer_sizes=self.hidden_layer_sizes, max_iter=self.epochs,
                        random_state=self.seed)

    def train(
        self,
        base: BCPolicy | str | os.PathLike[str] | None = None,
        progress: Callable[[dict[str, Any]], None] | None = None,
    ) -> DAggerResult:
        """Train the dog of this recipe.

        Parameters
        ----------
        base : BCPolicy or path, optional
            The trained policy of :attr:`plain` (or the file :meth:`BCPolicy.save` wrote it
            to), when it is at hand: DAgger continues from it (it is trained further in place)
            instead of training the plain stage again. Only for a recipe with DAgger rounds.
        progress : callable, optional
            Called with each DAgger round's history entry (:func:`dagger`).

        Returns
        -------
        DAggerResult
            The policy, everything it was trained on, and the history of the DAgger rounds
            (empty without DAgger).
        """
        if base is not None and not self.dagger_rounds:
            raise ValueError("base is the trained plain stage of a recipe with DAgger rounds; this recipe has none")
        demonstrations = self.demonstrations()
        if base is None:
            policy = self.policy().fit(demonstrations)
        elif isinstance(base, BCPolicy):
            base._check_fitted()
            policy = base
        else:
            policy = BCPolicy.load(base)
        if not self.dagger_rounds:
            return DAggerResult(policy, demonstrations)
        return dagger(
            policy, demonstrations, rounds=self.dagger_rounds, n_sheep=self.dagger_sheep or self.n_sheep,
            episodes_per_round=self.dagger_episodes, epochs=self.dagger_epochs, seed=self.seed,
            stopped=self.stopped, config=self.config(), progress=progress,
        )


# -- curriculum ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class CurriculumStage:
    """One stage of a curriculum (:func:`train_curriculum`): a flock size, a start spread, and how much teaching.

    Parameters
    ----------
    n_sheep : int
        Flock size of the stage's demonstrations and DAgger episodes.
    n_demos : int, default 0
        The expert's demonstration episodes in this stage.
    dagger_rounds : int, default 0
        DAgger rounds after them (the learner drives with ``n_sheep`` sheep, the expert labels).
        A stage needs demonstrations or DAgger rounds (or both).
    start_spread : float or None, default None
        Half-width of the square the sheep start in (:func:`stage_config`); None: the setup's.
    epochs : int or None, default None
        Epochs of training after the stage's demonstrations, on everything collected so far
        (None: the policy's default, :func:`default_epochs`).

    Examples
    --------
    >>> CurriculumStage(n_sheep=0, n_demos=5)
    Traceback (most recent call last):
        ...
    ValueError: n_sheep must be a positive integer, got 0
    """

    n_sheep: int
    n_demos: int = 0
    dagger_rounds: int = 0
    start_spread: float | None = None
    epochs: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_sheep", positive_int(self.n_sheep, "n_sheep"))
        object.__setattr__(self, "n_demos", non_negative_int(self.n_demos, "n_demos"))
        object.__setattr__(self, "dagger_rounds", non_negative_int(self.dagger_rounds, "dagger_rounds"))
        object.__setattr__(self, "start_spread", optional(positive_number)(self.start_spread, "start_spread"))
        object.__setattr__(self, "epochs", optional(positive_int)(self.epochs, "epochs"))
        if not self.n_demos and not self.dagger_rounds:
            raise ValueError(
                f"a curriculum stage needs demonstrations or DAgger rounds, got n_demos=0 and dagger_rounds=0 "
                f"(stage with {self.n_sheep} sheep)"
            )


def stage_config(config: HerdingConfig, start_spread: float | None) -> HerdingConfig:
    """``config`` with the sheep starting in a square of half-width ``start_spread``.

    Under a setup that draws the flock's centre (:attr:`dogsim.env.HerdingConfig.start_spread`,
    chapter 3) the half-width replaces its own; otherwise the start square keeps its centre (the
    middle of ``[start_low, start_high]``) and gets side ``2 start_spread``. None: ``config``.

    Raises
    ------
    ValueError
        When the start square leaves the field, naming the spread.
    """
    if start_spread is None:
        return config
    spread = positive_number(start_spread, "start_spread")
    if config.start_spread is not None:
        return config.replace(start_spread=spread)
    f = config.flock
    middle = 0.5 * (f.start_low + f.start_high)
    low, high = middle - spread, middle + spread
    if low < 0.0 or high > f.field_size:
        raise ValueError(
            f"start_spread {spread:g} puts the start square at [{low:g}, {high:g}]^2, outside the field "
            f"[0, {f.field_size:g}]^2: it must be at most {min(middle, f.field_size - middle):g}"
        )
    return config.replace(flock={"start_low": low, "start_high": high})


def parse_curriculum(text: str, n_demos: int | None = None, dagger_rounds: int = 0) -> list[CurriculumStage]:
    """Stages from their command-line form: ``"5,10,25"`` or ``"5:10,10:10,25:20:40"``.

    Each comma-separated item is ``N[:DEMOS[:SPREAD]]``: the flock size, the stage's
    demonstrations (default: ``n_demos`` split as evenly as possible over the stages, earlier
    stages first) and the start spread (:func:`stage_config`). Every stage gets
    ``dagger_rounds`` DAgger rounds.

    Examples
    --------
    >>> [(s.n_sheep, s.n_demos) for s in parse_curriculum("5,10,25", n_demos=10)]
    [(5, 4), (10, 3), (25, 3)]
    >>> parse_curriculum("")
    Traceback (most recent call last):
        ...
    ValueError: curriculum must list at least one stage (N[:DEMOS[:SPREAD]], comma-separated), got ''
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"curriculum must list at least one stage (N[:DEMOS[:SPREAD]], comma-separated), got {text!r}")
    items = [item.strip() for item in text.split(",")]
    parsed: list[tuple[int, int | None, float | None]] = []
    for item in items:
        parts = item.split(":")
        if not item or len(parts) > 3:
            raise ValueError(f"a curriculum stage must read N[:DEMOS[:SPREAD]], got {item!r} in {text!r}")
        try:
            sheep = int(parts[0])
            demos = int(parts[1]) if len(parts) > 1 and parts[1] else None
            spread = float(parts[2]) if len(parts) > 2 and parts[2] else None
        except ValueError:
            raise ValueError(f"a curriculum stage must read N[:DEMOS[:SPREAD]] with numbers, got {item!r}") from None
        parsed.append((sheep, demos, spread))
    missing = [k for k, (_, d, _) in enumerate(parsed) if d is None]
    shares: dict[int, int] = {}
    if missing:
        if n_demos is None:
            raise ValueError(f"the curriculum {text!r} gives no demonstrations for some stages: give n_demos (--demos)")
        n_demos = positive_int(n_demos, "n_demos")
        base, extra = divmod(n_demos, len(missing))
        shares = {k: base + (1 if j < extra else 0) for j, k in enumerate(missing)}
    return [
        CurriculumStage(n_sheep=sheep, n_demos=shares.get(k, demos or 0), dagger_rounds=dagger_rounds, start_spread=spread)
        for k, (sheep, demos, spread) in enumerate(parsed)
    ]


def _check_stages(stages: Any) -> list[CurriculumStage]:
    if isinstance(stages, str):
        return parse_curriculum(stages)
    if not isinstance(stages, Sequence) or len(stages) == 0:
        raise ValueError(f"stages must be a non-empty sequence of CurriculumStage, got {stages!r}")
    out = []
    for k, stage in enumerate(stages):
        if isinstance(stage, dict):
            stage = CurriculumStage(**stage)
        if not isinstance(stage, CurriculumStage):
            raise TypeError(f"stages[{k}] must be a CurriculumStage, got {type(stage).__name__}")
        out.append(stage)
    return out


def train_curriculum(
    policy: BCPolicy,
    stages: Sequence[CurriculumStage] | str,
    *,
    seed: int = 0,
    config: HerdingConfig | None = None,
    episodes_per_round: int = 40,
    dagger_epochs: int = 5,
    stopped: str = "keep",
    max_steps: int | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> DAggerResult:
    """Train ``policy`` through a curriculum: stage after stage, from few sheep to many (thesis 5.2).

    In every stage the expert demonstrates ``stage.n_demos`` episodes with ``stage.n_sheep``
    sheep starting within ``stage.start_spread`` (:func:`stage_config`), the demonstrations are
    added to everything collected before, and the policy is trained ``stage.epochs`` epochs on
    all of it, continuing from its weights (warm start; the first stage starts afresh unless
    ``policy`` is fitted already); then ``stage.dagger_rounds`` DAgger rounds with that flock
    (:func:`dagger`, ``episodes_per_round`` episodes, ``dagger_epochs`` epochs each).

    Every stage's episodes are new episodes of ``seed``: the demonstrations of stage k are the
    episode indices after all those used before (demonstrations and DAgger alike).

    Parameters
    ----------
    policy : BCPolicy
    stages : sequence of CurriculumStage (or dicts of their fields), or str
        The schedule; a string is read by :func:`parse_curriculum` (every stage must then give
        its demonstrations).
    seed : int, default 0
    config : HerdingConfig, optional
        The setup (default chapter 2's).
    episodes_per_round, dagger_epochs : int, default 40, 5
    stopped : {"keep", "skip"}, default "keep"
    max_steps : int, optional
        Default the configuration's.
    progress : callable, optional
        Called with each history entry.

    Returns
    -------
    DAggerResult
        The policy, everything it was trained on, and one history entry per stage's
        demonstrations (``stage``, ``n_sheep``, ``start_spread``, ``new_samples``,
        ``n_samples``, ``epochs``, ``seconds``) and per DAgger round (as :func:`dagger`'s, with
        ``stage``).

    Examples
    --------
    >>> stages = [CurriculumStage(5, n_demos=2, epochs=1), CurriculumStage(10, n_demos=2, epochs=1)]
    >>> result = train_curriculum(BCPolicy(random_state=0), stages, max_steps=40)
    >>> [(h["stage"], h["n_sheep"]) for h in result.history], result.policy.n_iter_
    ([(0, 5), (1, 10)], 2)
    """
    if not isinstance(policy, BCPolicy):
        raise TypeError(f"policy must be a BCPolicy, got {type(policy).__name__}")
    stages = _check_stages(stages)
    seed = non_negative_int(seed, "seed")
    config = HerdingConfig() if config is None else config
    configs = [stage_config(config, stage.start_spread) for stage in stages]  # every spread checked first
    one_of(STOPPED_CHOICES)(stopped, "stopped")
    history: list[dict[str, Any]] = []
    data: Demonstrations | None = None
    next_episode = 0
    saved = policy.get_params()["warm_start"], policy.get_params()["max_iter"]
    try:
        for k, (stage, stage_cfg) in enumerate(zip(stages, configs, strict=True)):
            if stage.n_demos:
                began = time.perf_counter()
                demos = collect_demonstrations(
                    stage.n_sheep, seed=seed, encoding=policy.encoding, stopped=stopped, config=stage_cfg,
                    max_steps=max_steps, episodes=range(next_episode, next_episode + stage.n_demos),
                )
                next_episode += stage.n_demos
                data = demos if data is None else data + demos
                epochs = stage.epochs if stage.epochs is not None else (saved[1] or default_epochs(policy.encoding))
                policy.set_params(warm_start=hasattr(policy, "pipeline_"), max_iter=epochs)
                policy.fit(data)
                entry = {"stage": k, "kind": "demonstrations", "n_sheep": stage.n_sheep,
                         "start_spread": stage.start_spread, "new_samples": len(demos), "n_samples": len(data),
                         "epochs": epochs, "seconds": time.perf_counter() - began}
                history.append(entry)
                if progress is not None:
                    progress(entry)
            if stage.dagger_rounds:
                if data is None:
                    raise ValueError(f"stage {k} has DAgger rounds but no demonstrations were given before it")
                result = dagger(
                    policy, data, rounds=stage.dagger_rounds, n_sheep=stage.n_sheep,
                    episodes_per_round=episodes_per_round, epochs=dagger_epochs, seed=seed, stopped=stopped,
                    config=stage_cfg, max_steps=max_steps, start_episode=next_episode,
                    progress=None if progress is None else (lambda h, k=k: progress({**h, "stage": k})),
                )
                next_episode += stage.dagger_rounds * episodes_per_round
                data = result.demonstrations
                history += [{**h, "stage": k, "kind": "dagger"} for h in result.history]
    finally:
        policy.set_params(warm_start=saved[0], max_iter=saved[1])
    assert data is not None  # the first stage has demonstrations or failed above
    return DAggerResult(policy, data, history)


__all__ = [
    "CLASSES",
    "CurriculumStage",
    "SAVE_FORMAT",
    "SAVE_FORMAT_VERSION",
    "DEFAULT_EPOCHS",
    "DEFAULT_TRAINING",
    "TRAINERS",
    "LR_SCHEDULES",
    "SCHEDULES",
    "BCPolicy",
    "CloningRecipe",
    "DAggerResult",
    "dagger",
    "default_epochs",
    "parse_curriculum",
    "setup_config",
    "stage_config",
    "train_curriculum",
    "training_epochs",
]
