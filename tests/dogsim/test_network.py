"""The numpy training loop of BCPolicy's network takes scikit-learn's Adam steps."""

import numpy as np
import pytest
from sklearn.neural_network import MLPClassifier

from dogsim._network import Network, train_epoch


@pytest.mark.parametrize("activation", ["relu", "tanh", "logistic", "identity"])
def test_an_epoch_is_the_step_of_mlpclassifier(activation):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(48, 5)).astype(np.float32)
    y = rng.integers(0, 8, size=48)
    net = Network.glorot((5, 16, 8, 8), np.random.RandomState(0), activation)
    clf = MLPClassifier((16, 8), activation=activation, alpha=1e-3, batch_size=48, learning_rate_init=1e-2,
                        random_state=0)
    clf.partial_fit(X, y, classes=np.arange(8))
    clf.coefs_ = [c.copy() for c in net.coefs]
    clf.intercepts_ = [b.copy() for b in net.intercepts]
    del clf._optimizer  # a fresh Adam from these weights, as the network's
    for _ in range(3):  # full batches: the same gradient whatever the order
        clf.partial_fit(X, y)
        loss = train_epoch(net, X, y, 48, 1e-2, 1e-3, np.random.RandomState(1), activation)
        assert loss == pytest.approx(clf.loss_, rel=1e-4)
    for ours, theirs in zip(net.coefs + net.intercepts, clf.coefs_ + clf.intercepts_, strict=True):
        np.testing.assert_allclose(ours, theirs, rtol=1e-3, atol=1e-5)


def test_set_weights_fills_the_flat_buffer():
    net = Network.empty((3, 4, 2))
    net.set_weights([np.ones((3, 4)), 2 * np.ones((4, 2))], [np.zeros(4), np.ones(2)])
    assert net.theta.sum() == 12 + 16 + 2 and net.coefs[1].shape == (4, 2)


def test_both_trainers_of_bcpolicy_take_the_same_full_batch_steps():
    from dogsim.bc import BCPolicy
    from dogsim.demos import collect_demonstrations

    demos = collect_demonstrations(6, 2, 0, max_steps=30)
    fits = [BCPolicy(hidden_layer_sizes=(16, 8), batch_size=len(demos), max_iter=2, random_state=0,
                     trainer=trainer).fit(demos) for trainer in ("numpy", "sklearn")]
    np.testing.assert_allclose(fits[0].predict_proba(demos.observations), fits[1].predict_proba(demos.observations),
                               rtol=1e-3, atol=1e-5)
    assert fits[0].loss_curve_ == pytest.approx(fits[1].loss_curve_, rel=1e-4)
    with pytest.raises(ValueError, match="trainer must be"):
        BCPolicy(trainer="torch").fit(demos)


def _numpy_epoch(net, X, y, batch_size, learning_rate, alpha, rng, activation, beta1=0.9, beta2=0.999, epsilon=1e-8):
    """The epoch as whole-array numpy expressions (the trainer before its passes were compiled)."""
    from dogsim._network import _activate, _derivative

    n_layers = len(net.sizes) - 1
    coefs, intercepts = net.coefs, net.intercepts
    grad_coefs, grad_intercepts = net._views(net.grad)
    order = rng.permutation(X.shape[0])
    for start in range(0, X.shape[0], batch_size):
        index = order[start:start + batch_size]
        layers = [X[index]]
        for i in range(n_layers):
            z = layers[-1] @ coefs[i]
            z += intercepts[i]
            if i < n_layers - 1:
                _activate(z, activation)
            layers.append(z)
        p = layers[-1]
        p -= p.max(axis=1, keepdims=True)
        np.exp(p, out=p)
        p /= p.sum(axis=1, keepdims=True)
        delta = p
        delta[np.arange(index.size), y[index]] -= 1
        for i in range(n_layers - 1, -1, -1):
            np.matmul(layers[i].T, delta, out=grad_coefs[i])
            grad_coefs[i] += alpha * coefs[i]
            grad_coefs[i] /= index.size
            np.mean(delta, axis=0, out=grad_intercepts[i])
            if i > 0:
                delta = delta @ coefs[i].T
                _derivative(delta, layers[i], activation)
        net.t += 1
        step = learning_rate * np.sqrt(1 - beta2 ** net.t) / (1 - beta1 ** net.t)
        net.m *= beta1
        net.m += net.grad * (1 - beta1)
        net.v *= beta2
        net.v += (net.grad * net.grad) * (1 - beta2)
        update = net.m / (np.sqrt(net.v) + epsilon)
        update *= step
        net.theta -= update


@pytest.mark.parametrize("activation", ["relu", "tanh", "logistic", "identity"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_compiled_passes_give_the_numbers_of_the_numpy_expressions(activation, dtype):
    rng = np.random.RandomState(3)
    X = rng.normal(size=(500, 6)).astype(dtype)
    y = rng.randint(0, 8, size=500)
    ours = Network.glorot((6, 32, 16, 8), np.random.RandomState(1), activation, dtype)
    theirs = Network.glorot((6, 32, 16, 8), np.random.RandomState(1), activation, dtype)
    for epoch in range(2):  # batches of 64 and a last one of 52
        train_epoch(ours, X, y, 64, 1e-3, 1e-4, np.random.RandomState(epoch), activation)
        _numpy_epoch(theirs, X, y, 64, 1e-3, 1e-4, np.random.RandomState(epoch), activation)
    for name in ("theta", "m", "v"):
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name), err_msg=name)
