"""The estimators from NumPy: the EKF's update against the formulas of MODEL.md written in NumPy
(range-bearing model, R*Psi, Joseph form), the categorical fusion against x * z^(1/Psi), and their
errors (the state is kept on a numerical failure)."""
import numpy as np
import pytest

import permap
from conftest import scene_path


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def ekf_step(x, P, pose, z, psi, sr=0.3, sb=0.1):
    """One 2D range-bearing EKF update (MODEL.md) in NumPy."""
    d = x - np.array(pose[:2])
    r2 = d @ d
    r = np.sqrt(r2)
    h = np.array([r, wrap(np.arctan2(d[1], d[0]) - pose[2])])
    H = np.array([[d[0] / r, d[1] / r], [-d[1] / r2, d[0] / r2]])
    R = np.diag([sr**2, sb**2]) * psi
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    nu = np.array(z) - h
    nu[1] = wrap(nu[1])
    I_KH = np.eye(2) - K @ H
    P2 = I_KH @ P @ I_KH.T + K @ R @ K.T
    return x + K @ nu, (P2 + P2.T) / 2


def test_ekf_update_follows_the_model():
    rng = np.random.default_rng(3)
    x, P = np.array([2.0, 3.0]), np.array([[0.5, 0.1], [0.1, 0.4]])
    ekf = permap.Ekf(x, P, update="ekf")
    assert ekf.dims == 2
    np.testing.assert_array_equal(ekf.mean, x)
    np.testing.assert_array_equal(ekf.covariance, P)
    for step in range(20):
        pose = (rng.uniform(-3, 8), rng.uniform(-3, 8), rng.uniform(0, 6))
        psi = rng.uniform(1.0, 5.0)
        z = ekf.predict(pose) + rng.normal(0, [0.3, 0.1])
        want_x, want_P = ekf_step(ekf.mean, ekf.covariance, pose, z, psi)
        ekf.update(z, pose, psi=psi)
        np.testing.assert_allclose(ekf.mean, want_x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ekf.covariance, want_P, rtol=1e-10, atol=1e-14)
    # A larger Psi fuses less: the covariance shrinks less.
    a, b = permap.Ekf(x, P), permap.Ekf(x, P)
    a.update([3.0, 0.2], (0.0, 0.0, 0.5), psi=1.0)
    b.update([3.0, 0.2], (0.0, 0.0, 0.5), psi=9.0)
    assert np.trace(a.covariance) < np.trace(b.covariance) < np.trace(P)


def test_ekf_predict_and_3d():
    ekf = permap.Ekf([3.0, 4.0], np.eye(2))
    np.testing.assert_allclose(ekf.predict([0.0, 0.0, 0.0]), [5.0, np.arctan2(4.0, 3.0)])
    e3 = permap.Ekf([1.0, 2.0, 1.5], np.eye(3) * 0.2)
    z = e3.predict([0.0, 0.0, 1.0, 0.0, 0.0])
    assert z.shape == (3,)
    e3.update(z + [0.05, 0.01, -0.01], [0.0, 0.0, 1.0, 0.0, 0.0], psi=2.0)
    assert e3.mean.shape == (3,) and e3.covariance.shape == (3, 3)
    assert np.trace(e3.covariance) < 0.6


def test_ekf_from_a_scene_target():
    scene = permap.Scene.load(scene_path("multi.json"))
    t = scene.to_dict()["targets"][1]
    ekf = permap.Ekf.from_target(scene, 1)
    np.testing.assert_array_equal(ekf.mean, t["position"])
    np.testing.assert_array_equal(ekf.covariance, t["covariance"])
    with pytest.raises(ValueError, match="target: 7 does not exist; the scene has 4 targets"):
        permap.Ekf.from_target(scene, 7)


def test_ekf_errors_keep_the_state():
    ekf = permap.Ekf([1.0, 1.0], np.eye(2))
    with pytest.raises(permap.NumericalError, match="numerical failure"):
        ekf.update([0.0, 0.0], (1.0, 1.0, 0.0), psi=1.0)  # the target at the sensor
    np.testing.assert_array_equal(ekf.mean, [1.0, 1.0])
    np.testing.assert_array_equal(ekf.covariance, np.eye(2))
    with pytest.raises(ValueError, match=r"psi: NaN; expected a finite number > 0"):
        ekf.update([1.0, 0.0], (0.0, 0.0, 0.0), psi=float("nan"))
    with pytest.raises(ValueError, match=r"z: has shape \(3,\); expected shape \(2,\)"):
        ekf.update([1.0, 0.0, 0.0], (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"pose: has shape \(2,\)"):
        ekf.update([1.0, 0.0], (0.0, 0.0))
    with pytest.raises(ValueError, match="not symmetric positive definite"):
        permap.Ekf([0.0, 0.0], [[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(ValueError, match=r"covariance: has shape \(3, 3\); expected \(2, 2\)"):
        permap.Ekf([0.0, 0.0], np.eye(3))
    with pytest.raises(ValueError, match=r"mean: has shape \(4,\); expected \(2,\) or \(3,\)"):
        permap.Ekf([0.0, 0.0, 0.0, 0.0], np.eye(4))


def test_categorical_fusion_tempers_by_psi():
    rng = np.random.default_rng(4)
    b0 = np.array([0.2, 0.3, 0.5])
    fusion = permap.CategoricalFusion(b0)
    want = b0.copy()
    for _ in range(10):
        z = rng.dirichlet([1, 1, 1])
        psi = rng.uniform(1, 4)
        want = want * z ** (1 / psi)
        want /= want.sum()
        fusion.update(z, psi=psi)
        np.testing.assert_allclose(fusion.belief, want, rtol=1e-12)
    p = fusion.belief
    assert fusion.entropy == pytest.approx(-(p * np.log(p)).sum(), rel=1e-12)
    fusion.update([0.3, 0.3, 0.4], (1.0, 2.0, 0.0), psi=2.0)  # a pose is accepted


def test_categorical_errors_keep_the_belief():
    fusion = permap.CategoricalFusion([0.0, 1.0, 0.0])
    with pytest.raises(permap.NumericalError, match="no probability mass"):
        fusion.update([1.0, 0.0, 0.0])
    np.testing.assert_array_equal(fusion.belief, [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match=r"z: has shape \(2,\); expected shape \(3,\)"):
        fusion.update([0.5, 0.5])
    with pytest.raises(ValueError, match="psi: 0; expected a finite number > 0"):
        fusion.update([0.3, 0.3, 0.4], psi=0.0)
    with pytest.raises(ValueError, match="belief: every class has probability 0"):
        permap.CategoricalFusion([0.0, 0.0])
    with pytest.raises(ValueError, match="belief: holds -0.5"):
        permap.CategoricalFusion([1.5, -0.5])
    scene = permap.Scene.load(scene_path("multi.json"))
    np.testing.assert_array_equal(permap.CategoricalFusion.from_target(scene, 0).belief, scene.to_dict()["targets"][0]["class_probs"])


def h2(x, pose):
    d = x - np.array(pose[:2])
    return np.array([np.hypot(d[0], d[1]), wrap(np.arctan2(d[1], d[0]) - pose[2])])


def jac2(x, pose):
    d = x - np.array(pose[:2])
    r2 = d @ d
    r = np.sqrt(r2)
    return np.array([[d[0] / r, d[1] / r], [-d[1] / r2, d[0] / r2]])


def iekf_step(x0, P, pose, z, psi, iterations=50, sr=0.3, sb=0.1):
    """The iterated EKF (MODEL.md) without its guard, for a case where every step lowers J."""
    R = np.diag([sr**2, sb**2]) * psi
    x = x0.copy()
    for _ in range(iterations):
        H = jac2(x, pose)
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        nu = np.array(z) - h2(x, pose)
        nu[1] = wrap(nu[1])
        x = x0 + K @ (nu + H @ (x - x0))
    H = jac2(x, pose)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    I_KH = np.eye(2) - K @ H
    return x, I_KH @ P @ I_KH.T + K @ R @ K.T


def ukf_step(x0, P, pose, z, psi, sr=0.3, sb=0.1):
    """The unscented update with alpha = 1, beta = 2, kappa = 3 - n (MODEL.md)."""
    n, c = 2, 3.0
    L = np.linalg.cholesky(c * P)
    X = [x0] + [x0 + L[:, i] for i in range(n)] + [x0 - L[:, i] for i in range(n)]
    Wm = np.array([(c - n) / c] + [0.5 / c] * (2 * n))
    Wc = Wm.copy()
    Wc[0] += 2.0
    Z = np.array([h2(x, pose) for x in X])
    zhat = np.array([Wm @ Z[:, 0], np.arctan2(Wm @ np.sin(Z[:, 1]), Wm @ np.cos(Z[:, 1]))])
    dZ = Z - zhat
    dZ[:, 1] = wrap(dZ[:, 1])
    dX = np.array(X) - x0
    S = (Wc[:, None] * dZ).T @ dZ + np.diag([sr**2, sb**2]) * psi
    Pxz = (Wc[:, None] * dX).T @ dZ
    K = Pxz @ np.linalg.inv(S)
    nu = np.array(z) - zhat
    nu[1] = wrap(nu[1])
    return x0 + K @ nu, P - K @ S @ K.T


@pytest.mark.parametrize("update,step", [("iekf", iekf_step), ("ukf", ukf_step)])
def test_iterated_and_unscented_updates_follow_the_model(update, step):
    rng = np.random.default_rng(8)
    x, P = np.array([2.0, 1.0]), np.array([[0.3, 0.05], [0.05, 0.2]])
    ekf = permap.Ekf(x, P, update=update)
    assert ekf.update_kind == update and update in repr(ekf)
    for _ in range(10):
        pose = (rng.uniform(-1, 0), rng.uniform(-1, 0), 0.5)
        psi = rng.uniform(1.0, 3.0)
        z = h2(np.array([2.1, 0.9]), pose) + rng.normal(0, [0.3, 0.1])
        want_x, want_P = step(ekf.mean, ekf.covariance, pose, z, psi)
        ekf.update(z, pose, psi=psi)
        np.testing.assert_allclose(ekf.mean, want_x, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(ekf.covariance, want_P, rtol=1e-7, atol=1e-12)
    # The default is the experiment's default estimator, the iterated EKF.
    assert permap.Ekf(x, P).update_kind == "iekf"
    assert permap.Ekf.from_target(permap.Scene.load(scene_path("multi.json")), 1).update_kind == "iekf"


def test_unknown_update_is_a_value_error_listing_the_names():
    with pytest.raises(ValueError, match=r"update: invalid request: unknown estimator \"kalman\"; expected ekf, iekf or ukf"):
        permap.Ekf([0.0, 1.0], np.eye(2), update="kalman")
