"""The contact gate skips MuJoCo's collision detection only where it would find nothing."""

import mujoco
import numpy as np

from aircatch.experiments.simulation import Simulation
from aircatch.messages import EventKind
from aircatch.world.contact_gate import ContactGate

# Two free bodies thrown at each other over a ground plane; the second carries an arm on a hinge,
# so its reach depends on a joint, and a third stands still as an obstacle on the ground.
_XML = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <geom name="ground" type="plane" size="20 20 1"/>
    <geom name="post" type="box" pos="0 3 1" size="0.2 0.2 1"/>
    <body name="a" pos="-3 0 2">
      <freejoint/>
      <geom type="sphere" size="0.2" mass="1"/>
    </body>
    <body name="b" pos="3 0 2.5">
      <freejoint/>
      <geom type="box" size="0.1 0.1 0.1" mass="1"/>
      <body name="b_arm" pos="0 0 0.1">
        <joint type="hinge" axis="0 1 0" damping="0.01"/>
        <geom type="capsule" fromto="0 0 0 0.6 0 0" size="0.03" mass="0.2"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_gate_says_possible_before_every_contact_and_skips_in_free_flight():
    m = mujoco.MjModel.from_xml_string(_XML)
    d = mujoco.MjData(m)
    qa, qb = m.jnt_dofadr[0], m.jnt_dofadr[1]
    d.qvel[qa:qa + 3] = [3.0, 0.4, 2.0]
    d.qvel[qb:qb + 3] = [-3.0, 0.0, 1.5]
    d.qvel[qb + 3:qb + 6] = [0.0, 4.0, 1.0]
    mujoco.mj_forward(m, d)
    gate = ContactGate(m, d, 5 * m.opt.timestep)
    verdicts, contacts = [], []
    for _ in range(600):
        possible = gate.possible()
        touched = False
        for _ in range(5):
            mujoco.mj_step(m, d)
            touched |= d.ncon > 0
        verdicts.append(possible)
        contacts.append(touched)
    verdicts, contacts = np.array(verdicts), np.array(contacts)
    # The bodies meet, then fall to the ground: contacts happen, and the gate foresaw each one.
    assert contacts.sum() > 10
    assert verdicts[contacts].all()
    # In free flight it lets detection be skipped.
    assert (~verdicts).sum() > 20


def test_world_with_the_gate_flies_and_lands_as_without_it(make_scenario, monkeypatch):
    def fly(sim):
        g = sim.vehicles["grabber"]
        g.arm_and_takeoff(4.0)
        sim.run_for(5.0)
        g.land()
        trace = []
        # 4 m down at LAND's 0.5 m/s, with the descent's start and touchdown.
        sim.run_for(10.0, lambda s: trace.append(s.world.data.qpos.copy()))
        return np.array(trace), [(e.t, e.kind, e.subject) for e in sim.world.events]

    gated = Simulation(make_scenario())
    skipped = []
    possible = gated.world._contact_gate.possible
    monkeypatch.setattr(gated.world._contact_gate, "possible",
                        lambda: skipped.append(not possible()) or not skipped[-1])
    trace, events = fly(gated)
    always = Simulation(make_scenario())
    monkeypatch.setattr(always.world._contact_gate, "possible", lambda: True)
    trace_always, events_always = fly(always)
    assert any(skipped) and not all(skipped)
    assert np.array_equal(trace, trace_always)
    assert events == events_always
    assert [kind for _, kind, _ in events] == [EventKind.GROUND_CONTACT]
