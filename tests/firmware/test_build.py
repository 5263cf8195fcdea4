"""`make firmware`'s cross build: the DWM1001 image with -Wall -Wextra -Werror, its hex, and the size
report within 64 KB of flash and 32 KB of RAM (a skip is a failure under PCC_REQUIRE: .ci/run)."""

from __future__ import annotations

import re
import subprocess

from tests.support import firmware

FLASH_LIMIT_BYTES = 65536
RAM_LIMIT_BYTES = 32768


def test_the_dwm1001_image_builds_and_fits():
    firmware.require_cross()
    firmware.make("cross")
    elf, hex_file, report = (firmware.BUILD / n for n in ("node-dwm1001.elf", "node-dwm1001.hex", "size.txt"))
    assert elf.exists() and hex_file.exists()
    text = report.read_text()
    print(text.strip())
    m = re.search(r"flash (\d+) bytes .* RAM (\d+) bytes", text)
    assert m, text
    flash, ram = int(m.group(1)), int(m.group(2))
    assert 0 < flash <= FLASH_LIMIT_BYTES and 0 < ram <= RAM_LIMIT_BYTES, text
    # a Cortex-M image: the vector table at 0, its first word the initial stack pointer in RAM
    first = hex_file.read_text().splitlines()
    data = next(line for line in first if line[7:9] == "00")  # the first data record
    sp = int.from_bytes(bytes.fromhex(data[9:17]), "little")
    assert data[3:7] == "0000" and 0x20000000 < sp <= 0x20010000, data
    machine = subprocess.run(["arm-none-eabi-readelf", "-h", str(elf)], capture_output=True, text=True).stdout
    assert "ARM" in machine and "Reset_Handler" in subprocess.run(
        ["arm-none-eabi-nm", str(elf)], capture_output=True, text=True).stdout
