"""`presence_ignore_areas_m`: floor areas whose reflections do not count as presence, turned into
CIR taps from the mesh's node positions (gateway/service/pipeline/room_monitor.py)."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.errors import UserError
from pcc.gateway.cli import with_simulated_room
from pcc.gateway.contract import MeshSpec
from pcc.gateway.service.pipeline.room_monitor import RoomMonitor, ignored_taps
from pcc.gateway.service.room_plan import RoomPlan
from pcc.gateway.service.settings import ServeSettings

NODES = ({"id": 0, "role": "transceiver", "x": 0.0, "y": 0.0, "z": 1.0},
         {"id": 1, "role": "transceiver", "x": 4.0, "y": 0.0, "z": 1.0},
         {"id": 2, "role": "receiver", "x": 2.0, "y": 4.0, "z": 1.0})
MESH = MeshSpec(links=("0-1", "0-2", "1-2"), first_path_tap=5, nodes=NODES)
DOOR = [[0.0, 3.0], [0.9, 3.0], [0.9, 3.9], [0.0, 3.9]]


def test_an_area_masks_a_few_taps_of_every_link():
    taps = ignored_taps([DOOR], MESH)
    assert taps.shape == (3, 90)
    assert all(0 < n < 30 for n in taps.sum(axis=1))
    # the door is nearer link 0-2 than link 0-1: its paths there are shorter, so earlier taps
    assert np.flatnonzero(taps[1])[0] < np.flatnonzero(taps[0])[0]
    assert ignored_taps([], MESH) is None


def test_a_bad_area_or_a_mesh_without_positions_is_refused():
    with pytest.raises(UserError, match=r"presence_ignore_areas_m\[0\].*degenerate"):
        ignored_taps([[[0, 0], [1, 1], [2, 2]]], MESH)
    unplaced = MeshSpec(links=MESH.links, first_path_tap=5,
                        nodes=tuple({**n, "x": None} if n["id"] == 2 else n for n in NODES))
    with pytest.raises(UserError, match="positions of the mesh's nodes"):
        ignored_taps([DOOR], unplaced)
    with pytest.raises(UserError, match="too much for presence to see anyone"):
        ignored_taps([[[-5, -5], [9, -5], [9, 9], [-5, 9]]], MESH)  # the whole room


def test_the_simulated_room_declares_its_door_and_a_setting_wins(tmp_path):
    """`pcc serve --simulate` resolves the scenario's room into the settings once (gateway/cli.py);
    the service then reads only the settings (`RoomPlan`)."""
    simulated = with_simulated_room(ServeSettings(data_dir=tmp_path, simulate=True))
    (area,) = RoomPlan.resolve(simulated, MESH).ignore_areas_m
    assert len(area) >= 3
    plan = RoomPlan.resolve(simulated, MESH)
    assert plan.outline() is not None and len(plan.walk_zone_m) == 4  # the scenario's floor and walking zone
    declared = with_simulated_room(ServeSettings(data_dir=tmp_path, simulate=True, presence_ignore_areas_m=[]))
    assert RoomPlan.resolve(declared, MESH).ignore_areas_m == []
    assert RoomPlan.resolve(ServeSettings(data_dir=tmp_path), MESH).ignore_areas_m == []
    monitor = RoomMonitor(n_links=3, n_taps=90, rate_hz=40.0, background_path=None, ignore=ignored_taps([DOOR], MESH))
    assert monitor.occupancy()["ignored_taps"] == int(ignored_taps([DOOR], MESH).sum())
