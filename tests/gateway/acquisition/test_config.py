"""Mesh configuration: defaults, file + environment + overrides, and refusals that name the field."""

from __future__ import annotations

import pytest

from pcc.errors import UserError
from pcc.gateway.acquisition.settings import DEFAULT_LINKS, MeshConfig, load_mesh_config


def test_defaults_are_the_papers_mesh():
    cfg = load_mesh_config()
    assert cfg.links == list(DEFAULT_LINKS)
    assert len(cfg.links) == 14
    assert [n.role for n in cfg.nodes] == ["transceiver"] * 4 + ["receiver"] * 2
    assert cfg.superframe_rate_hz == 40.0
    assert cfg.period_s == pytest.approx(0.025)
    assert cfg.transmitters == [0, 1, 2, 3]


def test_file_then_env_then_overrides(tmp_path, monkeypatch):
    path = tmp_path / "mesh.toml"
    path.write_text(
        """
[mesh]
superframe_rate_hz = 20.0
slot_length_s = 0.003
[mesh.radio]
channel = 2
[serve]
port = 9000
"""
    )
    cfg = load_mesh_config(path)
    assert cfg.superframe_rate_hz == 20.0 and cfg.radio.channel == 2 and cfg.slot_length_s == 0.003
    monkeypatch.setenv("PCC_SUPERFRAME_RATE_HZ", "25")
    monkeypatch.setenv("PCC_RADIO__CHANNEL", "7")
    monkeypatch.setenv("PCC_API_TOKEN", "not-ours")  # other areas' variables are not refused
    cfg = load_mesh_config(path)
    assert cfg.superframe_rate_hz == 25.0 and cfg.radio.channel == 7
    cfg = load_mesh_config(path, superframe_rate_hz=40.0, slot_length_s=None)
    assert cfg.superframe_rate_hz == 40.0 and cfg.slot_length_s == 0.003


def test_node_urls_replace_each_nodes_url(monkeypatch):
    urls = [f"socket://127.0.0.1:{9100 + i}" for i in range(6)]
    cfg = load_mesh_config(node_urls=",".join(urls))
    assert [n.url for n in cfg.nodes] == urls
    monkeypatch.setenv("PCC_NODE_URLS", ",".join(reversed(urls)))
    assert [n.url for n in load_mesh_config().nodes] == list(reversed(urls))
    with pytest.raises(UserError, match="node_urls"):
        load_mesh_config(node_urls="socket://127.0.0.1:1,socket://127.0.0.1:2")


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"superframe_rate_hz": -1}, "superframe_rate_hz"),
        ({"superframe_rate_hz": float("nan")}, "superframe_rate_hz"),
        ({"links": ["0-1", "0-x"]}, "links"),
        ({"links": ["0-1", "0-1"]}, "links"),
        ({"links": ["4-0"]}, "links"),
        ({"links": ["0-9"]}, "links"),
        ({"radio": {"channel": 6}}, "radio.channel"),
        ({"radio": {"prf_mhz": 32}}, "radio.prf_mhz"),
        ({"timing": {"node_timeout_s": 0}}, "timing.node_timeout_s"),
        ({"nodes": [{"id": 0, "role": "transceiver", "url": ""}]}, "nodes.0.url"),
        ({"nodes": [{"id": 0, "role": "boss", "url": "/dev/ttyACM0"}]}, "nodes.0.role"),
        ({"slot_length_s": 0.006}, "slot table does not fit"),
        ({"slot_length_s": 0.00005}, "shorter than one frame on air"),
        ({"colour": "red"}, "colour"),
        ({"node_urls": ",".join(["socket://nonsense"] * 6)}, "nodes.0.url: 'socket://nonsense': expected socket://HOST:PORT"),
        ({"node_urls": "ttyACM0,b,c,d,e,f"}, "not a device path"),
    ],
)
def test_invalid_configs_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(UserError) as info:
        load_mesh_config(**kwargs)
    assert field in str(info.value)
    assert "\n" not in str(info.value)


def test_bad_files(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        load_mesh_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("superframe_rate_hz = [")
    with pytest.raises(UserError, match="not valid TOML"):
        load_mesh_config(bad)
    typo = tmp_path / "typo.toml"
    typo.write_text("[timing]\nnode_timout_s = 1.0\n")
    with pytest.raises(UserError, match="timing.node_timout_s"):
        load_mesh_config(typo)


def test_config_is_frozen():
    cfg = MeshConfig()
    with pytest.raises(Exception):  # noqa: B017 - pydantic raises its own ValidationError
        cfg.superframe_rate_hz = 10.0


def test_ring_must_outlast_the_deadline():
    with pytest.raises(UserError, match="timing.ring_capacity"):
        load_mesh_config(timing={"epoch_deadline_s": 1.0, "ring_capacity": 16})


def test_shipped_default_file_is_the_defaults():
    from pathlib import Path

    from pcc import gateway
    path = Path(gateway.__file__).parent / "acquisition" / "mesh.default.toml"
    assert load_mesh_config(path) == MeshConfig()


def test_top_level_mesh_beside_other_tables(tmp_path):
    path = tmp_path / "gateway.toml"
    path.write_text("superframe_rate_hz = 20.0\n[serve]\nport = 8001\n[timing]\nhold_frames = 2\n")
    cfg = load_mesh_config(path)
    assert cfg.superframe_rate_hz == 20.0 and cfg.timing.hold_frames == 2
    path.write_text("superframe_rate = 20.0\n[serve]\nport = 8001\n")
    with pytest.raises(UserError, match="superframe_rate: Extra inputs"):
        load_mesh_config(path)
    path.write_text("superframe_rate_hz = 20.0\n[sevre]\nport = 8001\n")  # a misspelt table
    with pytest.raises(UserError, match=r"unknown table \[sevre\]"):
        load_mesh_config(path)
