import numpy as np
import pytest

from inchworm_lab.model.shape import InfeasibleActuation
from inchworm_lab.store import load_surrogate


def test_meets_its_bound_on_dense_and_random_points(surrogate, model):
    assert surrogate.max_error_cm <= 1e-9
    # independent points: a dense grid and random points of its own seed, boundary included
    al, ar = surrogate.sample_domain(n_grid=57, n_random=3000)
    rng = np.random.default_rng(99)
    u, th = np.sqrt(rng.random(3000)), rng.random(3000) * np.pi / 2
    r = surrogate.radius(th) * (1 - 1e-15)
    al = np.concatenate([al, u * r * np.cos(th)])
    ar = np.concatenate([ar, u * r * np.sin(th)])
    d = model.delta_lambda(al, ar)
    c = model.com_x(al, ar, d)
    v = surrogate.evaluate(al, ar)
    assert np.max(np.abs(v[:, 0] - d)) <= 1e-9
    assert np.max(np.abs(v[:, 1] - c)) <= 1e-9


def test_gradients(surrogate, model):
    rng = np.random.default_rng(3)
    al, ar = rng.random(50) * 0.6 + 0.01, rng.random(50) * 0.6 + 0.01
    _, gl, gr = surrogate.evaluate(al, ar, gradient=True)
    h = 1e-5
    fd_l = (model.delta_lambda(al + h, ar) - model.delta_lambda(al - h, ar)) / (2 * h)
    fd_r = (model.com_x(al, ar + h) - model.com_x(al, ar - h)) / (2 * h)
    np.testing.assert_allclose(gl[:, 0], fd_l, atol=1e-7)
    np.testing.assert_allclose(gr[:, 1], fd_r, atol=1e-7)


def test_outside_the_domain_raises(surrogate):
    with pytest.raises(InfeasibleActuation, match="feasible region ends"):
        surrogate.evaluate(1.0, 1.0)


def test_cache_round_trip(paper, surrogate, _isolated_cache):
    again = load_surrogate(paper, 1e-9)  # from the session cache
    pts = np.array([0.1, 0.5, 0.8]), np.array([0.7, 0.2, 0.8])
    np.testing.assert_array_equal(again.evaluate(*pts), surrogate.evaluate(*pts))
    assert again.report.max_error_cm == surrogate.report.max_error_cm


def test_corrupt_cache_is_rebuilt(paper, _isolated_cache):
    from inchworm_lab.model.surrogate import ShapeSurrogate, cache_key
    from inchworm_lab.store import NpzStore
    path = NpzStore().path(cache_key(ShapeSurrogate, paper, 1e-6, 14))
    assert path.parent == _isolated_cache
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"not an npz")
    sur = load_surrogate(paper, 1e-6)
    assert sur.max_error_cm <= 1e-6


def test_the_model_keeps_surrogates_in_the_store_it_is_handed(paper):
    """No store: built every time; a store: built once, then read back, the derived marker
    surrogate kept beside it; the model itself touches no file."""
    from inchworm_lab.model import surrogate as S
    from inchworm_lab.model.shape_fit import ShapeFitter

    class Counting(S.MemoryStore):
        def __init__(self):
            super().__init__()
            self.saved, self.loaded = [], []

        def save(self, key, arrays):
            self.saved.append(key)
            super().save(key, arrays)

        def load(self, key):
            got = super().load(key)
            if got is not None:
                self.loaded.append(key)
            return got

    store = Counting()
    first = S.load_surrogate(paper, 1e-6, store=store)
    again = S.load_surrogate(paper, 1e-6, store=store)
    assert len(store.saved) == 1 and store.loaded == store.saved and again.store is store
    pts = np.array([0.1, 0.5]), np.array([0.7, 0.2])
    np.testing.assert_array_equal(first.evaluate(*pts), again.evaluate(*pts))
    ShapeFitter(again, np.linspace(0, 1, 3)).prepare()
    assert len(store.saved) == 2  # the markers' surrogate, in the same store
