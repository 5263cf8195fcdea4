"""The C header is generated from the message dictionary, checked in, and never stale."""

from __future__ import annotations

from pcc.firmware_protocol.wire import cheader
from pcc.firmware_protocol.wire.registry import BY_TYPE


def test_the_checked_in_header_is_the_one_the_dictionary_makes():
    assert cheader.HEADER_PATH.read_text() == cheader.render(), (
        "firmware/proto/pcc_protocol.h is stale: run `python -m pcc.firmware_protocol.wire.cheader`")
    assert cheader.main(["--check"]) == 0


def test_check_mode_fails_on_a_header_that_differs(tmp_path, capsys):
    stale = tmp_path / "pcc_protocol.h"
    stale.write_text(cheader.render().replace("#define PCC_MAX_SLOTS 32u", "#define PCC_MAX_SLOTS 31u"))
    assert cheader.main(["--check", "--out", str(stale)]) == 1
    assert "stale" in capsys.readouterr().err
    assert cheader.main(["--check", "--out", str(tmp_path / "missing.h")]) == 1


def test_every_message_of_the_dictionary_is_in_the_header():
    text = cheader.render()
    for spec in BY_TYPE.values():
        name = spec.name
        assert f"#define PCC_{name}_TYPE 0x{int(spec.msg_type):02X}u" in text
        assert f"#define PCC_{name}_HEAD_BYTES {spec.layout.head_bytes}u" in text
        for i, field in enumerate(spec.layout.names):  # the field numbers NACK BAD_PARAMETER names
            assert f"#define PCC_{name}_FIELD_{field.upper()} {i}u" in text
