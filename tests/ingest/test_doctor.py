"""``armor doctor``: the table from real assembled streams, and the CLI against pty boards."""

import re

import numpy as np
from pty_board import PtyBoard

from armor_runtime.cli import main
from armor_runtime.ingest import protocol
from armor_runtime.ingest.assembler import Assembler
from armor_runtime.ingest.doctor import DoctorView
from armor_runtime.ingest.readers import ReaderStats

NS = 1_000_000_000


def test_table_shows_rates_ages_errors_and_health(tof40):
    asm = Assembler(tof40)
    view = DoctorView()
    uid = bytes.fromhex("3485187a1b2c0003")
    asm.feed(NS, "/dev/ttyACM0", protocol.encode_hello(3, 0, 0, uid, firmware=(1, 2, 3)))
    view.render(asm, 1.0)
    for i in range(15):  # one second of slots 0 and 1, with one corrupted frame and one gap
        for slot in (0, 1):
            f = protocol.encode_range(3, slot, i if i < 10 or slot else i + 1, i * 66_667, np.full(64, 800),
                                      np.full(64, 5))
            if i == 4 and slot == 1:
                f = f[:30] + bytes([f[30] ^ 1]) + f[31:]
            asm.feed(NS + (i + 1) * NS // 15, "/dev/ttyACM0", f)
    asm.feed(2 * NS, "/dev/ttyACM0", protocol.encode_health(3, 1, 1_000_000, 77, 950, 2400, 123 * 1024,
                                                            [(15, 0, 0, 1), (14, 3, 1, 1), (0, 9, 4, 2),
                                                             (0, 0, 0, 0)])
             + protocol.encode_text(3, 2, 1_000_000, "slot 2: sensor not answering"))
    gone = ReaderStats(failures=3, last_error="[Errno 2] could not open port /dev/ttyACM7")
    table = view.render(asm, 2.0, {"/dev/ttyACM7": gone})
    assert re.search(r"/dev/ttyACM7 +cannot open: \[Errno 2\] could not open port /dev/ttyACM7", table)
    row = next(ln for ln in table.splitlines() if "3485187a1b2c0003" in ln).split()
    assert row[0] == "3" and row[3] == "1.2.3" and row[4] == "up"
    # crc, malformed, resyncs, gaps (the skipped seq and the CRC-dropped frame), duplicates
    assert row[7:12] == ["1", "0", "1", "2", "0"]
    assert row[-3:] == ["77", "950/2400", "123"]
    sensors = {int(ln.split()[0]): ln for ln in table.splitlines() if ln[:3].strip().isdigit()}
    s12, s13, s14 = sensors[12].split(), sensors[13].split(), sensors[14].split()
    assert s12[3] == "15.0" and s13[3] == "14.0"  # Hz over the last refresh
    assert s13[6:9] == ["ok", "3", "1"] and s14[6] == "fault" and s14[4] == "never" and "STALE" in sensors[14]
    assert "slot 2: sensor not answering" in table
    assert "problem: board 0 (sensors 0-3) was not found on any port" in table


def test_armor_doctor_once_exits_by_health(tiny, tmp_path, capsys):
    tiny_path = str(tiny.path)
    a = PtyBoard(7, str(tmp_path / "b7"), slots=(1, 3), zones=16, rate_hz=10)
    b = PtyBoard(2, str(tmp_path / "b2"), slots=(0,), zones=16, rate_hz=10)
    try:
        rc = main(["doctor", "--once", "--wait", "1.5", "--constellation", tiny_path, "--ports", a.link, b.link])
        out = capsys.readouterr().out
        assert rc == 0, out
        assert "all boards placed" in out and "STALE" not in out
        rc = main(["doctor", "--once", "--wait", "1.0", "--constellation", tiny_path, "--ports", a.link])
        out = capsys.readouterr().out
        assert rc == 1 and "problem: board 2 (sensors 1-1) was not found on any port" in out
    finally:
        a.close()
        b.close()



def test_network_ports_are_shown_whole(tof40):
    """Two boards on one network host differ in their port and others in their host: the table's
    old cut to the last 22 characters turned socket://192.168.10.77:5001 into ...168.10.77:5001."""
    asm = Assembler(tof40)
    far = "socket://armor-bench-router.lan:5001"
    asm.feed(NS, far, protocol.encode_hello(3, 0, 0, bytes(8), firmware=(1, 2, 3)))
    down = "rfc2217://192.168.10.77:4002"
    table = DoctorView().render(asm, 1.0, {down: ReaderStats(failures=1, last_error="refused")})
    assert re.search(rf"^ +3 {re.escape(far)} ", table, re.M)
    assert re.search(rf"^ +\? {re.escape(down)} +cannot open: refused", table, re.M)
    by_id = "/dev/serial/by-id/usb-Espressif_USB_JTAG_serial_debug_unit_34:85:18:7A:1B:2C-if00"
    asm.feed(NS, by_id, protocol.encode_hello(4, 0, 0, bytes(8), firmware=(1, 2, 3)))
    assert by_id[-22:] in DoctorView().render(asm, 1.0) and by_id not in DoctorView().render(asm, 1.0)
