"""The fly config's comms section: own signing key, listed senders with roles; bad, weak and old
style keys and unbounded times are refused with the field named; `aircatch keygen`."""

import base64

import pytest
import yaml
from comms_fakes import KEYS, comms_config
from cryptography.hazmat.primitives import serialization

from aircatch.cli import main
from aircatch.errors import ScenarioError
from aircatch.mission.comms_keys import public_text
from aircatch.vehicle.mavlink_config import load_fly_config


def _load(tmp_path, comms):
    p = tmp_path / "fly.yaml"
    p.write_text(yaml.safe_dump({"comms": comms}))
    return load_fly_config(p).comms


def test_a_comms_config_gives_the_identity_and_the_senders_with_their_roles(tmp_path):
    comms = comms_config("grabber", "127.0.0.1:15700", ["127.0.0.1:15701"], ["tracker", "operator"])
    comms["senders"]["tracker"]["address"] = "127.0.0.1:15701"
    c = _load(tmp_path, comms)
    ident, ring = c.identity("grabber"), c.keyring()
    assert ident.name == "grabber" and public_text(ident.key) == public_text(KEYS["grabber"])
    assert ring.uavs() == ["tracker"] and ring.get("operator").role == "operator"
    assert ring.get("tracker").sends_from(("127.0.0.1", 15701)) and not ring.get("tracker").sends_from(("127.0.0.1", 9))


@pytest.mark.parametrize("change, field", [
    ({"key": "a long shared secret of before"}, "comms.key"),
    ({"key": " " * 16}, "comms.key"),
    ({"key": base64.b64encode(b" " * 32).decode()}, "comms.key"),
    ({"max_age_s": float("inf")}, "comms.max_age_s"),
    ({"max_age_s": float("nan")}, "comms.max_age_s"),
    ({"max_rate_hz": 1e9}, "comms.max_rate_hz"),
    ({"senders": {"tracker": {"role": "operator"}}}, "comms.senders.tracker"),
    ({"senders": {"tracker": {"role": "boss", "public_key": public_text(KEYS["tracker"])}}}, "comms.senders.tracker.role"),
    ({"senders": {"tracker": {"role": "tracker", "public_key": "not a key"}}}, "comms.senders.tracker"),
    ({"senders": {"tracker": {"role": "tracker", "public_key": public_text(KEYS["tracker"]), "address": "h:x"}}},
     "comms.senders.tracker"),
    ({"senders": {"no spaces": {"role": "tracker", "public_key": public_text(KEYS["tracker"])}}}, "comms.senders"),
])
def test_bad_comms_configs_name_the_field(tmp_path, change, field):
    comms = {**comms_config("grabber", "127.0.0.1:15700", [], ["tracker"]), **change}
    with pytest.raises(ScenarioError) as e:
        _load(tmp_path, comms)
    assert field in str(e.value)


def test_key_files_pem_and_weak(tmp_path):
    pem = KEYS["tracker"].private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                        serialization.NoEncryption())
    (tmp_path / "tracker.key").write_bytes(pem)
    (tmp_path / "weak.key").write_text(base64.b64encode(bytes(32)).decode())
    comms = {**comms_config("tracker", "127.0.0.1:15700", [], ["grabber"]), "key": None,
             "key_file": str(tmp_path / "tracker.key")}
    assert public_text(_load(tmp_path, comms).identity("tracker").key) == public_text(KEYS["tracker"])
    with pytest.raises(Exception, match="weak"):
        _load(tmp_path, {**comms, "key_file": str(tmp_path / "weak.key")}).identity("tracker")
    with pytest.raises(ScenarioError, match="senders lists nobody"):
        _load(tmp_path, {**comms, "senders": {}}).keyring()


def test_keygen_writes_a_key_pair_once(tmp_path, capsys):
    assert main(["keygen", "grabber", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "grabber.key").stat().st_mode & 0o077 == 0
    public = (tmp_path / "grabber.pub").read_text().strip()
    assert public in out
    comms = {"key_file": str(tmp_path / "grabber.key"),
             "senders": {"tracker": {"role": "tracker", "public_key": public_text(KEYS["tracker"])}}}
    assert public_text(_load(tmp_path, comms).identity("grabber").key) == public
    assert main(["keygen", "grabber", "--out", str(tmp_path)]) == 2  # never overwrites a key
