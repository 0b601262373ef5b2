"""The onboard runner takes a signed operator abort over the network, lands, and acknowledges it:
`send_abort` (what `aircatch abort` runs) hears the runner's own confirmation.  Flown against the
``aircatch sitl`` endpoint in-process."""

import threading
import time

import cv2
import numpy as np
import yaml
from comms_fakes import comms_config, identity, keyring
from mavlink_fakes import free_base_port, running_sitl

from aircatch.config.models import Role
from aircatch.mission.udp_comms import send_abort
from aircatch.onboard.runner import OnboardRunner
from aircatch.vehicle.mavlink_config import FlyConfig
from aircatch.vehicle.safety import SafetyState

SPEEDUP = 4.0


def test_the_runner_lands_on_an_operator_abort_and_confirms_it(make_scenario, tmp_path):
    sc = make_scenario()
    port = free_base_port(1, offsets=(0,))
    w = cv2.VideoWriter(str(tmp_path / "sky.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30, (320, 240))
    for _ in range(30 * 60):
        w.write(np.full((240, 320, 3), 180, np.uint8))
    w.release()
    with running_sitl(sc, SPEEDUP) as (srv, mav_port):
        (tmp_path / "scenario.yaml").write_text(yaml.safe_dump(sc.model_dump(mode="json")))
        cfg = FlyConfig.model_validate({
            "scenario": str(tmp_path / "scenario.yaml"), "drone_detector": False, "time_scale": SPEEDUP,
            "max_duration_s": 120.0, "mavlink": {"url": f"udpout:127.0.0.1:{mav_port}", "watchdog_timeout_s": 1.0},
            "comms": comms_config("grabber", f"127.0.0.1:{port}", [], ["operator"])})
        runner = OnboardRunner(cfg, Role.GRABBER, cameras=[f"grabber_body={tmp_path / 'sky.mp4'}"])
        result = {}
        th = threading.Thread(target=lambda: result.setdefault("r", runner.run()))
        th.start()
        try:
            end = time.monotonic() + 60
            while getattr(getattr(runner, "agent", None), "state", None) is None and time.monotonic() < end:
                time.sleep(0.05)
            confirmed = send_abort([("127.0.0.1", port)], identity("operator"), keyring("grabber"), "test",
                                   bind=("127.0.0.1", 0))
        finally:
            th.join(timeout=120)
    res = result["r"]
    assert confirmed == {"grabber": SafetyState.ABORTED.value}
    assert any("abort (operator abort from operator: test)" in e for _, e in res.safety_events), res.safety_events
    assert res.comms["rejected_forged"] == 0 and res.comms["delivered"] >= 1
