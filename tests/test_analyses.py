"""The design analyses: holding torques against hand-computed lever arms, torque figures against a case worked
out on paper, the payload bisection against the exact bound, the workspace estimator on known shapes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm
from itech_arm.dynamics.analysis import (
    LoadModel,
    PayloadLimit,
    Ratings,
    TorqueMetrics,
    accelerating_torque,
    extended_starts,
    largest_payload,
    most_extended_pose,
    move_target,
    sample_segments,
    time_rms,
    trajectory_utilisation,
    with_link_mass_total,
)
from itech_arm.dynamics.model import friction_torque
from itech_arm.kinematics.chain import tool_inertias
from itech_arm.kinematics.workspace import grid_volumes, manipulability, reachable_workspace, tool_points
from itech_arm.model.description import ArmDescription
from itech_arm.tasks.analyze import payload_run, torque_run
from itech_arm.trajectory.profiles import plan

ARM = Arm.default()
DESC = ARM.description
G = 9.81


def lever_arms(desc: ArmDescription, point: str) -> list[tuple[float, float]]:
    """(mass, distance along the arm from the shoulder centre) of every body beyond joint 1 at q = 0, by hand.

    At q = 0 the arm lies along +z0. Frames 1, 3, 5 have z along the arm (origins at 0, LA, LA + LF); frames 2,
    4, 6 have -y along the arm (origins at 0, LA, LA + LF). Every centre of mass sits on the arm's axis.
    """
    LA, LF = desc.LA, desc.LF
    origin = [0.0, 0.0, LA, LA, LA + LF, LA + LF]
    out = []
    for i, link in enumerate(desc.links):
        along = link.com[2] if i % 2 == 0 else -link.com[1]
        assert link.com[0] == 0.0 and (link.com[1] if i % 2 == 0 else link.com[2]) == 0.0
        out.append((link.mass, origin[i] + along))
    for m, c, _ in tool_inertias(desc):
        out.append((m, LA + LF - c[1]))
    out.append((1.0, LA + LF + (desc.LE if point == "tool" else 0.0)))  # the payload, per kg
    return out


@pytest.mark.parametrize("point", ["tool", "wrist"])
@pytest.mark.parametrize("total", [None, 7.2])
def test_holding_torque_is_m_g_l_when_stretched(point: str, total: float | None) -> None:
    desc = DESC if total is None else with_link_mass_total(DESC, total)
    m_pay = 2.0
    bodies = lever_arms(desc, point)
    bodies[-1] = (m_pay, bodies[-1][1])
    load = LoadModel(desc, point=point, payload_kg=m_pay)  # type: ignore[arg-type]
    g = load.gravity_torque(np.zeros(6))
    LA, LF = desc.LA, desc.LF
    # shoulder 2 carries every body beyond it; elbow 1 those beyond the elbow; the wrist those beyond the wrist
    want2 = G * sum(m * z for m, z in bodies[1:])
    want4 = G * sum(m * (z - LA) for m, z in bodies[3:])
    want6 = G * sum(m * (z - LA - LF) for m, z in bodies[5:])
    np.testing.assert_allclose(np.abs(g[[1, 3, 5]]), [want2, want4, want6], rtol=1e-12)
    np.testing.assert_allclose(g[[0, 2, 4]], 0.0, atol=1e-12)  # axes 1, 3 and 5 lie along the arm
    if point == "tool" and total is None:
        assert round(abs(g[1]), 2) == 29.18  # the figure the report quotes
        assert round(G * m_pay * (LA + LF + desc.LE), 2) == 11.88  # the payload's own share


def test_holding_torque_within_limits_is_cos_5_deg_of_stretched() -> None:
    load = LoadModel(DESC, payload_kg=2.0)
    qa, qb = extended_starts(DESC)
    g0 = load.gravity_torque(np.zeros(6))[1]
    # at (0, 5, 0, 5, 0, 0) deg the upper arm tilts 5 deg and the forearm 10 deg: between cos 10 and cos 5 of g0
    ga = load.gravity_torque(qa)[1]
    assert math.cos(math.radians(10)) * abs(g0) < abs(ga) < math.cos(math.radians(5)) * abs(g0)
    # turning the stretched arm about its own axis (start B) flips the sense of shoulder 2's holding torque
    assert np.sign(load.gravity_torque(qb)[1]) == -np.sign(ga)


def test_mass_scaling_keeps_centres_of_mass() -> None:
    k = 7.2 / sum(link.mass for link in DESC.links)
    scaled = with_link_mass_total(DESC, 7.2)
    assert [s.com for s in scaled.links] == [link.com for link in DESC.links]
    np.testing.assert_allclose([s.inertia for s in scaled.links], k * np.array([link.inertia for link in DESC.links]))
    # the links' share of g scales by k, the tool's does not
    q = np.array([0.3, 1.1, -0.4, 1.3, 0.2, 0.5])
    no_links = dataclasses.replace(DESC, links=tuple(dataclasses.replace(lk, mass=1e-12) for lk in DESC.links))
    g_tool = LoadModel(no_links).gravity_torque(q)
    g_full, g_scaled = LoadModel(DESC).gravity_torque(q), LoadModel(scaled).gravity_torque(q)
    np.testing.assert_allclose(g_scaled - g_tool, k * (g_full - g_tool), atol=1e-9)
    with pytest.raises(ValueError, match="positive"):
        with_link_mass_total(DESC, 0.0)


def zero_gravity(desc: ArmDescription) -> ArmDescription:
    return dataclasses.replace(desc, mounting=dataclasses.replace(desc.mounting, gravity_body=(0.0, 0.0, 0.0)))


def test_torque_figures_against_a_hand_computed_move() -> None:
    # Without gravity, the wrist (joint 6) moving alone needs exactly tau6 = D66 qdd6: D66 is constant (the last
    # body's inertia about its own axis) and no Coriolis term acts on it. D66 by hand, about axis z6:
    desc = zero_gravity(DESC)
    m_pay = 0.5
    link = desc.links[5]
    D66_links = link.inertia[2] + link.mass * (link.com[0] ** 2 + link.com[1] ** 2)
    D66_links += sum(I[2, 2] + m * (c[0] ** 2 + c[1] ** 2) for m, c, I in tool_inertias(desc))
    D66_links += m_pay * desc.LE**2
    D66 = D66_links + desc.joints[5].actuator.armature
    q0 = most_extended_pose(desc)
    q1 = q0.copy()
    delta, tf = 0.8, 1.0
    q1[5] += delta
    r = torque_run(Arm(desc), [q0, q1], profile="cubic", duration=tf, payload_kg=m_pay, rate=2000.0)
    w = r["joints"][5]
    a_peak = 6 * delta / tf**2  # Eq. 26: peak |qdd| at both ends
    assert w["peak_torque"] == pytest.approx(D66 * a_peak, rel=1e-12)
    assert w["rms_torque"] == pytest.approx(D66 * a_peak / math.sqrt(3), rel=1e-6)  # qdd is linear in t
    assert w["peak_gear_torque"] == pytest.approx(D66_links * a_peak, rel=1e-12)  # the rotor is on the motor side
    assert w["peak_speed"] == pytest.approx(1.5 * delta / tf, rel=1e-12)
    # |tau qd| = D66 36 delta^2 / tf^3 |(s - s^2)(1 - 2s)|, largest at s = 1/2 - sqrt(3)/6
    # where it is D66 6 delta^2 / (sqrt(3) tf^3)
    assert w["peak_power"] == pytest.approx(D66 * 6 * delta**2 / (math.sqrt(3) * tf**3), rel=1e-6)
    assert r["within_limits"] and r["torque"] == "Eq. 27 + rotor inertia (no friction)"


def test_friction_and_armature_options() -> None:
    q0 = most_extended_pose(DESC)
    q1 = q0 + 0.3
    tr = sample_segments(plan([q0, q1], vmax=DESC.velocity_limits, amax=DESC.acceleration_limits), 100.0)
    base, fric, bare = (
        LoadModel(DESC, payload_kg=1.0, **kw).torques(tr)  # type: ignore[arg-type]
        for kw in ({}, {"friction": True}, {"armature": False})
    )
    np.testing.assert_allclose(fric.tau - base.tau, friction_torque(DESC, tr.qd), atol=1e-12)
    np.testing.assert_allclose(base.tau - bare.tau, DESC.armature * tr.qdd, atol=1e-10)
    # the gear carries neither the friction nor the rotor's inertia torque
    np.testing.assert_allclose(fric.tau_gear, base.tau_gear, atol=1e-12)
    np.testing.assert_allclose(bare.tau_gear, base.tau_gear, atol=1e-10)
    np.testing.assert_allclose(bare.tau, bare.tau_gear, atol=1e-12)
    r = torque_run(ARM, [q0, q1], rate=100.0, friction=True, armature=False)
    assert r["torque"] == "Eq. 27 (links only) + friction"


def test_time_rms() -> None:
    t = np.linspace(0.0, 2.0, 2001)
    x = np.column_stack([np.full_like(t, 3.0), np.sin(np.pi * t)])
    np.testing.assert_allclose(time_rms(t, x), [3.0, 1 / math.sqrt(2)], rtol=1e-6)
    np.testing.assert_allclose(time_rms([0.0], [[-2.0, 1.0]]), [2.0, 1.0])


def test_sample_segments_keeps_both_sides_of_a_waypoint() -> None:
    path = plan([[0.0] * 6, [0.5] * 6, [0.0] * 6], vmax=[1.0] * 6, amax=[4.0] * 6)
    tr = sample_segments(path, 37.0)  # a rate that does not land on the waypoint
    k = np.flatnonzero(np.diff(tr.t) == 0)
    assert k.size == 1  # the waypoint appears twice
    a = 6 * 0.5 / path.segments[0].duration ** 2
    np.testing.assert_allclose(tr.qdd[k[0]], -a)  # end of the first segment, decelerating
    np.testing.assert_allclose(tr.qdd[k[0] + 1], -a)  # start of the way back, accelerating the other way
    np.testing.assert_allclose(tr.qdd[0], a)
    assert tr.t[-1] == pytest.approx(path.duration)


# --- the payload bisection --------------------------------------------------------------------------------------
def exact_bound(tau0: np.ndarray, tau1: np.ndarray, limit: np.ndarray) -> float:
    """The largest m with |tau0 + m tau1| <= limit everywhere (tau0 within the limit): a closed form."""
    with np.errstate(divide="ignore"):
        m = np.where(tau1 != 0, (limit - np.sign(tau1) * tau0) / np.abs(tau1), np.inf)
    return float(m.min())


@pytest.mark.parametrize("point", ["tool", "wrist"])
def test_bisection_lands_on_the_limit(point: str) -> None:
    qa = extended_starts(DESC)[1]
    target = move_target(qa, math.pi / 2, DESC.lower, DESC.upper, range(6))
    tr = sample_segments(plan([qa, target, qa], vmax=DESC.velocity_limits, amax=DESC.acceleration_limits), 60.0)
    load = LoadModel(DESC, point=point)  # type: ignore[arg-type]
    pt = load.payload_torques(tr)
    r = Ratings.of(DESC)
    tol = 1e-4
    res = largest_payload(trajectory_utilisation(pt, r, "torque_limit"), tol_kg=tol)
    assert res.failing_kg is not None and 0 < res.failing_kg - res.payload_kg <= tol

    def worst(m: float) -> float:
        load.set_payload(m)  # the real model, rebuilt inertia, not the affine shortcut
        return float(TorqueMetrics.of(load.torques(tr)).utilisation(r).max())

    assert worst(res.payload_kg) <= 1.0 < worst(res.payload_kg + 2 * tol)
    assert worst(res.payload_kg - 2 * tol) <= 1.0
    assert res.limiting_joint == int(np.argmax(TorqueMetrics.of(pt.at(res.failing_kg)).utilisation(r)))
    want = exact_bound(pt.base.tau, pt.per_kg, r.torque_limit)
    assert want - tol <= res.payload_kg <= want


def test_payload_torques_are_affine_and_match_the_dynamics() -> None:
    q0 = extended_starts(DESC)[0]
    tr = sample_segments(plan([q0, DESC.home], vmax=DESC.velocity_limits, amax=DESC.acceleration_limits), 40.0)
    load = LoadModel(DESC, payload_kg=0.7)
    pt = load.payload_torques(tr)
    assert load.payload_kg == 0.7
    for m in (0.0, 1.3, 4.0):
        load.set_payload(m)
        np.testing.assert_allclose(pt.at(m).tau, load.torques(tr).tau, atol=1e-10)
        # and the Dynamics layer (a model built with the payload in it) agrees at the tool point
        k = len(tr.t) // 3
        np.testing.assert_allclose(
            pt.at(m).tau[k], ARM.inverse_dynamics(tr.q[k], tr.qd[k], tr.qdd[k], payload_kg=m), atol=1e-10
        )


@given(st.floats(0.0, 0.99), st.floats(1e-3, 10.0), st.floats(0.5, 2.0))
def test_bisection_on_affine_checks(a: float, b: float, c: float) -> None:
    # utilisation a + b m on one joint, c x that on another: the exact answer is (1 - a) / (b max(1, c))
    res = largest_payload(lambda m: np.array([a + b * m, c * (a + b * m)]), ceiling_kg=1e4, tol_kg=1e-6)
    s = max(1.0, c)
    want = (1 / s - a) / b if a * s <= 1 else 0.0
    if a * s > 1:
        assert res.unloaded_over and res.payload_kg == 0.0
    elif want <= 0:  # exactly at the limit unloaded (utilisation 1 is within it): nothing to spare
        assert res.payload_kg == 0.0 and not res.unloaded_over
    else:
        assert want - 1e-6 <= res.payload_kg <= want <= res.failing_kg  # type: ignore[operator]
        assert res.limiting_joint == (1 if c > 1 else 0)


def test_largest_payload_edges() -> None:
    r = largest_payload(lambda m: np.array([1.2 + m]))
    assert r == PayloadLimit(0.0, 0.0, 0, 1) and r.unloaded_over
    r = largest_payload(lambda m: np.array([0.1 + m / 1000]), ceiling_kg=20.0)
    assert r.capped and r.payload_kg == 20.0 and r.failing_kg is None
    with pytest.raises(ValueError, match="NaN"):
        largest_payload(lambda m: np.array([np.nan]))
    with pytest.raises(ValueError, match="positive"):
        largest_payload(lambda m: np.zeros(1), tol_kg=0.0)


def test_sizing_envelope() -> None:
    load = LoadModel(DESC, payload_kg=2.0)
    q = extended_starts(DESC)[0]
    t = accelerating_torque(load, q, 1, 4.0)
    assert t == pytest.approx(abs(load.gravity_torque(q)[1]) + load.mass_matrix(q)[1, 1] * 4.0)
    fr = LoadModel(DESC, payload_kg=2.0, friction=True)
    assert accelerating_torque(fr, q, 1, 4.0) == pytest.approx(t + DESC.joints[1].coulomb)


def test_payload_run_small() -> None:
    r = payload_run(ARM, profiles=["cubic"], points=["tool"], masses=["given"], rate=40.0, tol_kg=1e-2)
    rd = r["readings"][0]
    assert abs(rd["holding"]["stretched"][1]) == pytest.approx(29.18, abs=5e-3)
    sh2 = rd["one_joint"]["cubic"][1]
    assert sh2["moving_joint_only"]["payload_kg"] >= sh2["every_joint"]["payload_kg"]  # fewer joints checked
    assert sh2["moving_joint_only"]["start"] == 1  # raising the arm (start B) is the harder case
    figures = {row["figure"].strip(): row for row in r["paper"]}
    assert figures["shoulder 2 holding torque, 2 kg, stretched q = 0"]["paper"] == 20.0
    with pytest.raises(ValueError, match="profile"):
        payload_run(ARM, profiles=["sine"])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="outside"):
        payload_run(ARM, starts=[np.zeros(6)], profiles=["cubic"])
    with pytest.raises(ValueError, match="stroke"):
        payload_run(ARM, stroke=0.0)


def test_ratings() -> None:
    r = Ratings.of(DESC)
    np.testing.assert_allclose(r.torque_limit, [71.0, 71.0, 28.9, 28.9, 28.9, 28.9])
    np.testing.assert_allclose(r.motor_continuous, [71.04, 71.04, 28.9, 28.9, 28.9, 28.9])
    assert r.paper[:2] == (71.0, 71.0) and r.paper[2] is None
    assert (r.torque_limit <= r.gear_repeated_peak).all()  # the paper's rule: motor below what the gear survives
    with pytest.raises(ValueError, match="unknown limit"):
        r.limit("bogus")  # type: ignore[arg-type]


# --- the workspace ----------------------------------------------------------------------------------------------
@given(arrays(np.float64, (20, 6), elements=st.floats(-3.2, 3.2)))
def test_tool_points_match_fk(Q: np.ndarray) -> None:
    np.testing.assert_allclose(tool_points(DESC.dh, DESC.tool_transform(), Q), ARM.fk_batch(Q)[:, :3, 3], atol=1e-14)


@given(arrays(np.float64, 6, elements=st.floats(-3.2, 3.2)))
def test_manipulability_is_det_j(q: np.ndarray) -> None:
    with np.errstate(divide="ignore"):  # numpy's det of an exactly singular J
        det = np.linalg.det(ARM.jacobian(q))
    assert float(manipulability(q, DESC.LA, DESC.LF)) == pytest.approx(abs(det), abs=1e-12)


def test_grid_volumes_of_a_ball() -> None:
    # Mark the voxels a ball touches, as the workspace sampler does (a voxel counts once any point in it is
    # reachable): the outer volume overstates the ball, the inner one understates it, their mean is within a few
    # per cent (4% high here, at a voxel of 4% of the radius).
    r, v = 0.5, 0.02
    lo = (np.arange(64) - 32) * v  # voxel corners
    near = np.clip(0.0, lo, lo + v)  # the point of each voxel's extent nearest the centre, per axis
    X, Y, Z = np.meshgrid(near, near, near, indexing="ij")
    inner, outer = grid_volumes(X**2 + Y**2 + Z**2 <= r * r, v)
    ball = 4 / 3 * math.pi * r**3
    assert inner < ball < outer
    assert 0.5 * (inner + outer) == pytest.approx(ball, rel=0.05)


def test_reachable_workspace_coarse() -> None:
    lo, hi = ARM.joint_limits
    ws = reachable_workspace(DESC.dh, DESC.tool_transform(), lo, hi, voxel=0.06, samples=20000, seed=3)
    inner, outer = ws.volumes
    reach = DESC.LA + DESC.LF + DESC.LE
    assert 0 < inner < ws.volume < outer < 4 / 3 * math.pi * (reach + 0.06 * math.sqrt(3)) ** 3
    assert ws.reach_max <= reach + 1e-12 and (ws.bbox_max <= reach + 1e-12).all()
    assert ws.rounds > 0 and ws.evaluations > 20000
    # a point out of reach is never marked; the stretched tool point is
    i = np.floor((np.array([0.0, 0.0, reach - 1e-3]) - ws.origin) / ws.voxel).astype(int)
    assert ws.occupied[tuple(i)]
    with pytest.raises(ValueError, match="voxel"):
        reachable_workspace(DESC.dh, DESC.tool_transform(), lo, hi, voxel=0.0)
