"""Minibatch Adam training of :class:`dogsim.bc.BCPolicy`'s network, in numpy (private).

The same network, loss and optimiser as :class:`sklearn.neural_network.MLPClassifier` with
``solver="adam"`` (Glorot-uniform initial weights, softmax output, log-loss plus ``alpha / 2``
times the squared weights per minibatch, Adam with beta1 0.9, beta2 0.999, epsilon 1e-8), written
for speed: the weights and biases live in one flat float32 buffer, so Adam updates all of them
with a few whole-array operations, and the forward and backward passes write into reused
buffers. With one BLAS thread an epoch takes about 1.3 times less CPU time than
``MLPClassifier.partial_fit`` at batches of 200 and about 1.8 times less at batches of 64 (the
measurements are on ``docs/studies/performance.md``). :class:`~dogsim.bc.BCPolicy` keeps the
fitted weights in its scikit-learn pipeline, which predicts with them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: the hidden activations that :func:`train_epoch` knows, as scikit-learn names them
ACTIVATIONS = ("identity", "logistic", "tanh", "relu")


@dataclass
class Network:
    """Weights, biases and Adam's state of a fully connected network, in one flat buffer each.

    ``coefs[i]`` (fan_in x fan_out) and ``intercepts[i]`` are views into ``theta``; the moments
    ``m`` and ``v`` and the gradient ``grad`` have ``theta``'s layout; ``t`` is Adam's step count.
    """

    sizes: tuple[int, ...]
    theta: np.ndarray
    grad: np.ndarray
    m: np.ndarray
    v: np.ndarray
    t: int = 0

    @classmethod
    def empty(cls, sizes: Sequence[int], dtype: type = np.float32) -> Network:
        sizes = tuple(int(s) for s in sizes)
        n = sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:], strict=True))
        zeros = lambda: np.zeros(n, dtype=dtype)  # noqa: E731
        return cls(sizes, zeros(), zeros(), zeros(), zeros())

    @classmethod
    def glorot(cls, sizes: Sequence[int], rng: np.random.RandomState, activation: str = "relu",
               dtype: type = np.float32) -> Network:
        """Fresh weights as scikit-learn draws them: uniform in +-sqrt(f / (fan_in + fan_out)).

        f is 2 for the logistic activation and 6 otherwise; weights and biases alike.
        """
        net = cls.empty(sizes, dtype)
        factor = 2.0 if activation == "logistic" else 6.0
        for coef, intercept in zip(net.coefs, net.intercepts, strict=True):
            bound = np.sqrt(factor / (coef.shape[0] + coef.shape[1]))
            coef[...] = rng.uniform(-bound, bound, coef.shape)
            intercept[...] = rng.uniform(-bound, bound, intercept.shape)
        return net

    def _views(self, buffer: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        coefs, intercepts, start = [], [], 0
        for a, b in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            coefs.append(buffer[start:start + a * b].reshape(a, b))
            start += a * b
            intercepts.append(buffer[start:start + b])
            start += b
        return coefs, intercepts

    @property
    def coefs(self) -> list[np.ndarray]:
        return self._views(self.theta)[0]

    @property
    def intercepts(self) -> list[np.ndarray]:
        return self._views(self.theta)[1]

    def set_weights(self, coefs: Sequence[np.ndarray], intercepts: Sequence[np.ndarray]) -> None:
        """Copy ``coefs`` and ``intercepts`` (of this network's shapes) into ``theta``."""
        for mine, theirs in zip(self.coefs + self.intercepts, list(coefs) + list(intercepts), strict=True):
            mine[...] = theirs


def _activate(z: np.ndarray, activation: str) -> None:
    if activation == "relu":
        np.maximum(z, 0, out=z)
    elif activation == "tanh":
        np.tanh(z, out=z)
    elif activation == "logistic":
        np.negative(z, out=z)
        np.exp(z, out=z)
        z += 1
        np.reciprocal(z, out=z)


def _derivative(delta: np.ndarray, a: np.ndarray, activation: str) -> None:
    """``delta *= f'`` in terms of the activation's output ``a``."""
    if activation == "relu":
        delta *= a > 0
    elif activation == "tanh":
        delta *= 1 - a * a
    elif activation == "logistic":
        delta *= a * (1 - a)


def train_epoch(
    net: Network,
    X: np.ndarray,
    y: np.ndarray,
    batch_size: int,
    learning_rate: float,
    alpha: float,
    rng: np.random.RandomState,
    activation: str = "relu",
    beta1: float = 0.9,
    beta2: float = 0.999,
    epsilon: float = 1e-8,
) -> float:
    """One pass over ``(X, y)`` in shuffled minibatches, one Adam step each; the mean log-loss.

    ``X`` (n x sizes[0], of ``net``'s dtype) and integer classes ``y`` in 0..sizes[-1]-1.
    Returns the epoch's loss as scikit-learn reports it: the mean over samples of each
    minibatch's log-loss plus ``alpha / 2`` times the squared weights over the minibatch size.
    """
    n = X.shape[0]
    n_layers = len(net.sizes) - 1
    coefs, intercepts = net.coefs, net.intercepts
    grad_coefs, grad_intercepts = net._views(net.grad)
    dtype = net.theta.dtype
    order = rng.permutation(n)
    total = 0.0
    scratch = np.empty_like(net.theta)
    for start in range(0, n, batch_size):
        index = order[start:start + batch_size]
        size = index.size
        layers = [X[index]]
        for i in range(n_layers):
            z = layers[-1] @ coefs[i]
            z += intercepts[i]
            if i < n_layers - 1:
                _activate(z, activation)
            layers.append(z)
        p = layers[-1]  # softmax in place
        p -= p.max(axis=1, keepdims=True)
        np.exp(p, out=p)
        p /= p.sum(axis=1, keepdims=True)
        rows = np.arange(size)
        chosen = p[rows, y[index]]
        total += -float(np.log(np.clip(chosen, np.finfo(dtype).eps, None)).sum())
        squared = float(np.dot(net.theta, net.theta) - sum(float(np.dot(b, b)) for b in intercepts))
        total += 0.5 * alpha * squared
        delta = p
        delta[rows, y[index]] -= 1
        for i in range(n_layers - 1, -1, -1):
            np.matmul(layers[i].T, delta, out=grad_coefs[i])
            grad_coefs[i] += alpha * coefs[i]
            grad_coefs[i] /= size
            np.mean(delta, axis=0, out=grad_intercepts[i])
            if i > 0:
                delta = delta @ coefs[i].T
                _derivative(delta, layers[i], activation)
        # Adam on the whole flat buffer (the moments of weights and biases at once)
        net.t += 1
        step = learning_rate * np.sqrt(1 - beta2 ** net.t) / (1 - beta1 ** net.t)
        net.m *= beta1
        np.multiply(net.grad, 1 - beta1, out=scratch)
        net.m += scratch
        net.v *= beta2
        np.multiply(net.grad, net.grad, out=scratch)
        scratch *= 1 - beta2
        net.v += scratch
        np.sqrt(net.v, out=scratch)
        scratch += epsilon
        np.divide(net.m, scratch, out=scratch)
        scratch *= step
        net.theta -= scratch
    return total / n
