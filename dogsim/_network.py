"""Minibatch Adam training of :class:`dogsim.bc.BCPolicy`'s network, in numpy and numba (private).

The same network, loss and optimiser as :class:`sklearn.neural_network.MLPClassifier` with
``solver="adam"`` (Glorot-uniform initial weights, softmax output, log-loss plus ``alpha / 2``
times the squared weights per minibatch, Adam with beta1 0.9, beta2 0.999, epsilon 1e-8), written
for speed: the weights and biases live in one flat float32 buffer, the matrix products go to
BLAS, and the passes between them are compiled (numba): the bias and the ReLU in one pass, the
ReLU's derivative with the bias gradient in one pass, the weight decay and Adam's update of
every weight and bias in one pass. Each compiled pass does, element by element, the float
operations of the numpy expressions it replaces, in their order, so it gives the same numbers
(``tests/dogsim/test_network.py`` checks it bit for bit). What it saves is measured on
``docs/studies/performance.md``. :class:`~dogsim.bc.BCPolicy` keeps the fitted weights in its
scikit-learn pipeline, which predicts with them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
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

    def weight_ranges(self) -> np.ndarray:
        """(start, stop) of each weight matrix in the flat buffers, shape (n_layers, 2)."""
        ranges, start = [], 0
        for a, b in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            ranges.append((start, start + a * b))
            start += a * b + b
        return np.array(ranges, dtype=np.intp)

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


#: numpy's error model: a division by zero gives inf or nan, as in numpy, instead of Python's
#: check and exception, which keeps LLVM from vectorising the loops (Adam's pass took 3x longer)
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _add_bias_relu(z, b):  # pragma: no cover - compiled
    """``z += b`` then ``np.maximum(z, 0, out=z)``, in one pass."""
    zero = z.dtype.type(0)
    for r in range(z.shape[0]):
        for c in range(z.shape[1]):
            value = z[r, c] + b[c]
            z[r, c] = value if value >= zero else zero


@_jit
def _relu_back_mean(delta, a, mean):  # pragma: no cover - compiled
    """``delta *= a > 0`` (``a`` the ReLU's output), then ``mean[:] = delta.mean(axis=0)``."""
    one = delta.dtype.type(1)
    zero = delta.dtype.type(0)
    for c in range(delta.shape[1]):
        mean[c] = zero
    for r in range(delta.shape[0]):
        for c in range(delta.shape[1]):
            value = delta[r, c] * (one if a[r, c] > zero else zero)
            delta[r, c] = value
            mean[c] += value
    size = delta.dtype.type(delta.shape[0])
    for c in range(delta.shape[1]):
        mean[c] = mean[c] / size


@_jit
def _column_mean(delta, mean):  # pragma: no cover - compiled
    """``mean[:] = delta.mean(axis=0)``: the rows summed in order, then divided by their number."""
    zero = delta.dtype.type(0)
    for c in range(delta.shape[1]):
        mean[c] = zero
    for r in range(delta.shape[0]):
        for c in range(delta.shape[1]):
            mean[c] += delta[r, c]
    size = delta.dtype.type(delta.shape[0])
    for c in range(delta.shape[1]):
        mean[c] = mean[c] / size


@_jit
def _adam(theta, grad, m, v, weights, alpha, size, step, beta1, beta2, epsilon, rest1, rest2):  # pragma: no cover
    """Finish the weights' gradients and take Adam's step on every weight and bias, in one pass.

    ``weights``: (start, stop) of each weight matrix in the flat buffer; there ``grad`` holds
    ``a.T @ delta`` and becomes ``(grad + alpha * theta) / size`` (the biases' entries are
    their gradients already). Then ``m = beta1 m + (1 - beta1) g``, ``v = beta2 v + (1 - beta2)
    g^2``, ``theta -= step m / (sqrt(v) + epsilon)``, with ``rest1``, ``rest2`` the numbers 1 -
    beta1, 1 - beta2 (rounded from float64, as numpy rounds them). Every constant comes in the
    buffer's dtype but ``step``, a float64 (numpy multiplies by it in float64, then rounds).
    """
    dtype = theta.dtype.type
    for w in range(weights.shape[0]):
        for k in range(weights[w, 0], weights[w, 1]):
            grad[k] = (grad[k] + alpha * theta[k]) / size
    for k in range(theta.shape[0]):
        g = grad[k]
        mk = m[k] * beta1 + g * rest1
        vk = v[k] * beta2 + (g * g) * rest2
        m[k] = mk
        v[k] = vk
        theta[k] = theta[k] - dtype((mk / (np.sqrt(vk) + epsilon)) * step)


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
    dtype = net.theta.dtype.type
    weights = net.weight_ranges()
    alpha_, beta1_, beta2_, epsilon_ = dtype(alpha), dtype(beta1), dtype(beta2), dtype(epsilon)
    order = rng.permutation(n)
    total = 0.0
    for start in range(0, n, batch_size):
        index = order[start:start + batch_size]
        size = index.size
        layers = [X[index]]
        for i in range(n_layers):
            z = layers[-1] @ coefs[i]
            if i == n_layers - 1:
                z += intercepts[i]
            elif activation == "relu":
                _add_bias_relu(z, intercepts[i])
            else:
                z += intercepts[i]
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
        _column_mean(delta, grad_intercepts[n_layers - 1])
        for i in range(n_layers - 1, -1, -1):
            np.matmul(layers[i].T, delta, out=grad_coefs[i])  # finished by _adam
            if i > 0:
                delta = delta @ coefs[i].T
                if activation == "relu":
                    _relu_back_mean(delta, layers[i], grad_intercepts[i - 1])
                else:
                    _derivative(delta, layers[i], activation)
                    _column_mean(delta, grad_intercepts[i - 1])
        net.t += 1
        step = learning_rate * np.sqrt(1 - beta2 ** net.t) / (1 - beta1 ** net.t)
        _adam(net.theta, net.grad, net.m, net.v, weights, alpha_, dtype(size), float(step), beta1_, beta2_,
              epsilon_, dtype(1 - beta1), dtype(1 - beta2))
    return total / n
