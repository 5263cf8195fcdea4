"""The mosquitto ACL of docs/mqtt.md ("Who may command"), taken from the document as it stands, on a
real broker: Home Assistant's user presses the button, another user's command never reaches the
gateway, an anonymous client is not let in, and the gateway's states reach Home Assistant."""

from __future__ import annotations

import asyncio
import re
import shutil
import subprocess
import time

import paho.mqtt.client as paho
import pytest

from pcc.gateway.service.bus import Bus
from pcc.gateway.service.mqtt.publisher import MqttPublisher
from pcc.gateway.service.mqtt.settings import MqttSettings
from tests.support.broker import MOSQUITTO_HOW, Mosquitto, Recorder, mosquitto_binary
from tests.support.procs import REPO
from tests.support.require import require

pytestmark = [pytest.mark.asyncio, pytest.mark.realtime]  # as test_mqtt_broker: deadlines, run alone

GW = "acl"
USERS = {"pcc": "gw-pass", "homeassistant": "ha-pass", "other": "other-pass"}


def documented_acl() -> str:
    text = (REPO / "docs" / "mqtt.md").read_text()
    block = re.search(r"```\n(# /etc/mosquitto/acl.*?)```", text, re.S)
    assert block, "docs/mqtt.md lost its ACL"
    return block.group(1)


@pytest.fixture
def locked_broker(tmp_path):
    require("mosquitto", mosquitto_binary() is not None and shutil.which("mosquitto_passwd") is not None, MOSQUITTO_HOW)
    passwd = tmp_path / "passwd"
    for i, (user, password) in enumerate(USERS.items()):
        subprocess.run(["mosquitto_passwd", *(["-c"] if i == 0 else []), "-b", str(passwd), user, password],
                       check=True, capture_output=True)
    passwd.chmod(0o600)
    acl = tmp_path / "acl"
    acl.write_text(documented_acl())
    acl.chmod(0o600)
    broker = Mosquitto(tmp_path, extra_conf=f"allow_anonymous false\npassword_file {passwd}\nacl_file {acl}\n").start()
    yield broker
    broker.stop()


async def test_only_home_assistant_may_command(locked_broker):
    port = locked_broker.port
    pressed: list[str] = []

    async def capture(payload: str) -> None:
        pressed.append(payload)

    settings = MqttSettings(url=f"mqtt://127.0.0.1:{port}", username="pcc", password=USERS["pcc"], gateway_id=GW,
                            reconnect_min_s=0.1, reconnect_max_s=0.4)
    pub = MqttPublisher(settings, Bus(), commands={"capture_empty_room": capture})
    ha = Recorder(port, f"pcc/{GW}/#", username="homeassistant", password=USERS["homeassistant"])
    other = Recorder(port, f"pcc/{GW}/#", username="other", password=USERS["other"])
    await pub.start()
    try:
        deadline = time.monotonic() + 10
        while not any(m.payload == "online" for m in ha.on(f"pcc/{GW}/status")):
            assert time.monotonic() < deadline, "Home Assistant's user did not see the gateway come online"
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.3)  # the command subscription
        await asyncio.to_thread(other.publish, f"pcc/{GW}/command/capture_empty_room", "PRESS")  # denied by the ACL
        await asyncio.sleep(0.5)
        assert pressed == []
        await asyncio.to_thread(ha.publish, f"pcc/{GW}/command/capture_empty_room", "PRESS")
        deadline = time.monotonic() + 5
        while not pressed:
            assert time.monotonic() < deadline, "Home Assistant's command did not reach the gateway"
            await asyncio.sleep(0.05)
        assert pressed == ["PRESS"]
        # nobody without a user gets in
        anonymous = paho.Client(paho.CallbackAPIVersion.VERSION2, client_id="anonymous")
        codes: list = []
        anonymous.on_connect = lambda c, u, f, rc, p: codes.append(rc)
        anonymous.connect("127.0.0.1", port)
        anonymous.loop_start()
        deadline = time.monotonic() + 5
        while not codes:
            assert time.monotonic() < deadline
            await asyncio.sleep(0.05)
        anonymous.loop_stop()
        anonymous.disconnect()
        assert codes[0].is_failure, codes
    finally:
        await pub.stop()
        ha.close()
        other.close()
