"""World-level behaviour: determinism, cameras and their ground truth, sensors, the geofence."""

import cv2
import mujoco
import numpy as np
import pytest

from aircatch.config import load_scenario
from aircatch.errors import InvalidStateError, WorldError
from aircatch.experiments.simulation import Simulation
from aircatch.messages import BodyVelocityCommand, EventKind
from aircatch.world.cameras import CameraRig


def _trajectory(sc, seed, seconds=6.0):
    sim = Simulation(sc, seed=seed)
    for v in sim.vehicles.values():
        v.arm_and_takeoff(v.cfg.hold_altitude_m)
    out = []
    sim.run_for(seconds, lambda s: out.append(np.concatenate(
        [s.world.body_state(n).p for n in (*s.world.uav_names, "target", "ball")])))
    return np.array(out)


def test_same_seed_same_trajectory_and_seed_matters():
    sc = load_scenario("collaborative")
    a, b = _trajectory(sc, 3), _trajectory(sc, 3)
    assert np.array_equal(a, b)
    c = _trajectory(sc, 4)
    assert not np.array_equal(a, c)


def _red_centroid(image):
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    mask = ((hsv[..., 0] < 10) | (hsv[..., 0] > 170)) & (hsv[..., 1] > 120) & (hsv[..., 2] > 50)
    ys, xs = np.nonzero(mask)
    return (xs.mean(), ys.mean(), len(xs)) if len(xs) else None


@pytest.mark.parametrize("camera", ["grabber_body", "grabber_ee"])
def test_rendered_ball_centroid_agrees_with_projection(make_scenario, camera):
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [6.0, 0.6, 8.3]}})
    sim = Simulation(sc)
    g = sim.vehicles["grabber"]
    g.arm_and_takeoff(6.0)
    sim.run_for(7.0)
    rig = CameraRig(sim.world)
    frame = rig.render(camera)
    assert frame.image.shape == (480, 640, 3) and frame.image.dtype == np.uint8
    u, v, depth = rig.project(camera, sim.world.ball_position())
    assert 4.0 < depth < 8.0
    found = _red_centroid(frame.image)
    assert found is not None and found[2] > 100
    assert abs(found[0] - u) < 2.0 and abs(found[1] - v) < 2.0
    # fy of the C920 at 640x480: about 605 px (43.3 deg vertical field of view).
    assert frame.intrinsics.fy == pytest.approx(605, abs=2)
    rig.close()


def test_culling_geoms_out_of_view_leaves_every_pixel_as_it_was(make_scenario):
    sc = make_scenario(target={"pattern": {"type": "hover", "center_m": [6.0, 0.6, 8.3]}})
    sim = Simulation(sc)
    sim.vehicles["grabber"].arm_and_takeoff(6.0)
    sim.run_for(7.0)
    culled, plain = CameraRig(sim.world), CameraRig(sim.world)
    plain._cull_out_of_view = False
    for camera in culled.names:
        image = culled.render(camera).image
        scene = next(iter(culled._renderers.values())).scene
        blanked = sum(scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_NONE for i in range(scene.ngeom))
        # Its own legs and rotors, at least, are out of a UAV camera's view.
        assert blanked >= 4
        assert np.array_equal(image, plain.render(camera).image)
    culled.close()
    plain.close()


def test_camera_pose_follows_the_vehicle(make_scenario):
    sim = Simulation(make_scenario())
    rig = CameraRig(sim.world)
    R, p = rig.pose("grabber_body")
    p_B, R_WB = sim.world.pose("grabber")
    # Optical axis (camera z) along body x; image down (camera y) along world -z.
    assert np.allclose(R[:, 2], R_WB[:, 0], atol=1e-6)
    assert np.allclose(R[:, 1], -R_WB[:, 2], atol=1e-6)
    assert np.linalg.norm(p - (p_B + R_WB @ [0.1, 0.0, 0.2])) < 1e-6
    with pytest.raises(WorldError):
        rig.intrinsics("nope")


def test_lidar_reads_height_and_grab_switch_open_at_start(make_scenario):
    sim = Simulation(make_scenario())
    g = sim.vehicles["grabber"]
    g.arm_and_takeoff(4.0)
    sim.run_for(7.0)
    z = sim.world.body_state("grabber").p[2]
    assert g.lidar_altitude() == pytest.approx(z, abs=0.03)
    assert g.grab_switch() is False
    assert sim.world.ball_attached


def test_geofence_breach_is_an_event(make_scenario):
    sc = make_scenario(arena={"size_x": 12.0, "size_y": 12.0, "height": 20.0},
                       target={"pattern": {"type": "hover", "center_m": [0.0, 5.0, 8.0]}})
    sim = Simulation(sc)
    g = sim.vehicles["grabber"]
    g.arm_and_takeoff(3.0)
    sim.run_for(5.0)
    sim.run_for(5.0, lambda s: g.send_body_velocity(BodyVelocityCommand(s.t, np.array([4.0, 0, 0]), 0.0)))
    breaches = [e for e in sim.world.events if e.kind == EventKind.GEOFENCE_BREACH]
    assert breaches and breaches[0].subject == "grabber"


def test_bad_interventions_are_refused(make_scenario):
    sim = Simulation(make_scenario())
    with pytest.raises(InvalidStateError):
        sim.world.set_external_force("ball", (0.0, np.nan, 0.0))
    with pytest.raises(WorldError):
        sim.world.set_external_force("nothing", (0.0, 0.0, 0.0))
    with pytest.raises(WorldError):
        sim.world.set_ball_motion((0, 0, 1), (0, 0, 0))
    with pytest.raises(WorldError):
        sim.world.body_state("nobody")
