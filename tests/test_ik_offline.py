"""The offline IK (one NLP over the path's samples): its error at every sample, its smoothness
term, its start, its limits, and the numbers of its result."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from workbench.errors import WorkbenchError
from workbench.ocp.ik import Scheme, solve_clik
from workbench.ocp.ik_offline import OfflineIK, solve_offline_ik
from workbench.ocp.laws import FirstOrder
from workbench.ocp.resolvers import Pinv
from workbench.tasks import TaskSpace

PLANAR_Q0 = np.array([-0.32, 0.78, 0.90])
XY = TaskSpace(("x", "y"))


def test_offline_nlp_has_a_tiny_error_at_every_sample(scara, stairway_task, scara_q0):
    task = stairway_task.until(3.0)
    off = OfflineIK(stride=10).solve(scara, task, Scheme(), scara_q0)
    online = solve_clik(scara, task, Scheme(), scara_q0)
    assert np.abs(off.errors).max() <= 1e-8
    assert np.abs(online.errors[0]).max() > 0.01
    T = scara.fk(off.joints.q)
    assert np.max(np.linalg.norm(T[:, :3, 3] - task.every(10).p, axis=1)) <= 1e-8


def test_offline_smoothness_removes_self_motion_noise_of_a_redundant_arm(planar3r, planar_task):
    """On a redundant task every joint path with zero error is optimal but for the smoothness
    term: with it the NLP removes null-space noise of the initial guess, without it keeps it."""
    task = planar_task.until(1.0).every(20)
    exact = solve_clik(planar3r, planar_task.until(1.0), Scheme(XY, FirstOrder(K=50.0), Pinv()), PLANAR_Q0)
    rng = np.random.default_rng(3)
    init = exact.joints.q[::20] + 0.02 * rng.normal(size=(task.t.size, 3))
    scheme = Scheme(XY, FirstOrder(), Pinv())
    rough = solve_offline_ik(planar3r, task, scheme, PLANAR_Q0, smoothness=0.0, q_init=init)
    smooth = solve_offline_ik(planar3r, task, scheme, PLANAR_Q0, smoothness=1e-4, q_init=init)
    roughness = lambda q: float(np.sum(np.diff(q, 2, axis=0) ** 2))  # noqa: E731
    assert np.abs(smooth.errors[:, :2]).max() < 1e-4 and np.abs(rough.errors[:, :2]).max() < 1e-8
    assert roughness(smooth.joints.q) < 0.1 * roughness(rough.joints.q)
    kept, noise = (rough.joints.q - exact.joints.q[::20]).ravel(), (init - exact.joints.q[::20]).ravel()
    # started from the guess, the run without smoothness keeps part of its noise (the null-space
    # part): its deviation from the exact path follows the noise (0.39; from q0 alone: 0.06)
    assert kept @ noise / (np.linalg.norm(kept) * np.linalg.norm(noise)) > 0.25


def test_a_stride_that_leaves_three_samples_is_enough(scara, stairway_task):
    task = stairway_task.until(0.02)  # 21 samples, stride 10: samples 0, 10, 20
    q0 = scara.analytic_ik.point(task.p[0], task.phi[0], 1)
    r = OfflineIK(stride=10).solve(scara, task, Scheme(), q0)
    assert r.joints.t.tolist() == pytest.approx([0.0, 0.01, 0.02])


def test_the_offline_nlp_starts_from_q0_without_a_guess_and_keeps_its_limits(scara, stairway_task, capfd):
    task = stairway_task.until(2.0).every(50)
    q0 = scara.analytic_ik.point(task.p[0], task.phi[0], 1)
    r = solve_offline_ik(scara, task, Scheme(), q0)
    assert np.abs(r.errors[:, :4]).max() < 1e-8
    assert capfd.readouterr().out == ""  # IPOPT stays quiet
    lim = 0.5 * (q0[1] + r.joints.q[:, 1].max())  # halfway along the elbow's travel
    assert r.joints.q[:, 1].max() > q0[1] + 0.02, r.joints.q[:, 1].max() - q0[1]
    tight = replace(scara.limits, q_max=np.array([10.0, lim, 1.0, 10.0]))
    held = solve_offline_ik(scara, task, Scheme(), q0, tight)
    assert held.joints.q[:, 1].max() <= lim + 1e-8
    assert np.abs(held.errors[:, :3]).max() > 1e-3  # the limit costs tracking


def test_offline_ik_refuses_too_few_samples_and_too_many_components(scara, planar3r, stairway_task, planar_task):
    with pytest.raises(WorkbenchError, match="100 leaves fewer than 3 of the 101 samples") as exc:
        OfflineIK(stride=100).solve(scara, stairway_task.until(0.1), Scheme(), np.zeros(4))
    assert exc.value.key == "offline.stride"
    with pytest.raises(WorkbenchError, match="4 components for 3 joints") as exc:
        solve_offline_ik(planar3r, planar_task.until(0.1), Scheme(TaskSpace(("x", "y", "z", "phi"))), PLANAR_Q0)
    assert exc.value.key == "task"


def test_offline_ik_uses_its_limits_in_the_warm_start_and_the_nlp(planar3r, planar_task):
    """OfflineIK.solve hands its limits on: the joint stays under q_max in the result."""
    limits = replace(planar3r.limits, q_max=np.array([3.0, 2.8, 1.1]))
    r = OfflineIK(stride=20).solve(planar3r, planar_task, Scheme(XY, FirstOrder(K=50.0), Pinv()), PLANAR_Q0, limits)
    assert r.joints.q[:, 2].max() <= 1.1 + 1e-8 and r.joints.t.size == len(range(0, planar_task.t.size, 20))
    assert np.abs(r.errors[:, :2]).max() < 1e-5


def test_the_offline_result_holds_every_error_w_and_rates_by_central_differences(scara, stairway_task):
    task = stairway_task.until(1.0).every(20)
    q0 = scara.analytic_ik.point(task.p[0], task.phi[0], 1)
    r = solve_offline_ik(scara, task, Scheme(), q0)
    assert r.errors.shape == (task.t.size, 7) and r.w.shape == (task.t.size,)
    assert np.allclose(r.w, 0.25 * np.abs(np.sin(r.joints.q[:, 1])), atol=1e-12)
    dq = np.gradient(r.joints.q, task.t, axis=0)
    assert np.allclose(r.joints.dq, dq, atol=1e-12) and np.allclose(r.joints.ddq, np.gradient(dq, task.t, axis=0))
    assert list(r.qp_status.values()) == [1] and list(r.qp_status)[0].startswith("Solve")
    assert 0.1 < r.step_us < 1e6  # IPOPT's time over the samples [us]
    j = int(np.argmax(q0 - r.joints.q.min(axis=0)))  # the joint that moves down the most
    assert r.joints.q[:, j].min() < q0[j] - 0.01
    bound = 0.5 * (q0[j] + r.joints.q[:, j].min())
    low = replace(scara.limits, q_min=np.where(np.arange(4) == j, bound, scara.limits.q_min))
    held = solve_offline_ik(scara, task, Scheme(), q0, low)
    assert held.joints.q[:, j].min() >= bound - 1e-8 and held.joints.q[:, j].min() < bound + 1e-4


def test_the_derivatives_handed_to_ipopt_are_casadi_s_ad_of_the_nlp(scara, stairway_task):
    """grad_f and hess_lag (each sample's blocks and the smoothness band) against CasADi's
    gradient and Hessian of the NLP's f, at a random point of 13 samples with a large weight."""
    import casadi as ca

    from workbench.ocp.ik_offline import err_parts, offline_nlp

    task = stairway_task.until(3.0).every(250)
    space = TaskSpace(("x", "y", "z", "phi"))
    nlp, d = offline_nlp(ca.Function("err", *err_parts(scara, space)), task, smoothness=0.3)
    x = nlp["x"]
    H, g = ca.hessian(nlp["f"], x)
    ad = ca.Function("ad", [x], [nlp["f"], g, ca.triu(H)])
    point = np.random.default_rng(5).uniform(-1.0, 1.0, x.numel())
    f0, g0, H0 = (np.array(v) for v in ad(point))
    f1, g1 = (np.array(v) for v in d["grad_f"](point, []))
    H1 = np.array(ca.densify(d["hess_lag"](point, [], 2.0, [])))
    assert task.t.size == 13 and np.abs(f1 - f0).max() <= 1e-12 * abs(f0).max()
    assert np.abs(g1 - g0).max() <= 1e-10 * np.abs(g0).max()
    assert np.abs(H1 - 2.0 * np.array(ca.densify(H0))).max() <= 1e-10 * np.abs(H0).max()  # lam_f scales it
