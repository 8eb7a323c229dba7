#!/usr/bin/env python3
"""Writes the seed corpora of tests/fuzz/corpus/ from a drive CSV that
`lprcal simulate` wrote (docs/reliability.md). The text seeds are real files
trimmed to a few cycles; the binary seeds (CAN frames, Modbus registers) are
those cycles encoded as docs/protocol.md lays them out, in the record format
the harnesses read (fuzz_can_frames.cc, fuzz_modbus_registers.cc).

    tests/fuzz/make-seeds.py SIM_DIR      # SIM_DIR from: lprcal simulate --out SIM_DIR
"""

import os
import struct
import sys
import zlib

BASE = 0x300
here = os.path.dirname(os.path.abspath(__file__))


def out(target, name, data):
    directory = os.path.join(here, "corpus", target)
    os.makedirs(directory, exist_ok=True)
    with open(os.path.join(directory, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def read_cycles(drive_csv, count):
    """The first `count` cycles as (counter, time_s, [(id, mm, level, error)])."""
    cycles = {}
    with open(drive_csv) as f:
        header = f.readline().strip().split(",")
        for line in f:
            row = dict(zip(header, line.strip().split(",")))
            c = int(row["cycle"])
            if c not in cycles and len(cycles) == count:
                break
            level = row.get("level_db", "")
            ranges = cycles.setdefault(c, (float(row.get("time_s") or 0), []))[1]
            ranges.append((int(row["transponder"]), round(float(row["range_m"]) * 1000),
                           round(float(level)) if level else -128, int(row.get("error_code") or 0)))
    return [(c, t, r) for c, (t, r) in sorted(cycles.items())]


def range_frame(cycle, r):
    tid, mm, level, error = r
    mm = 0xFFFFFF if error and mm == 0 else mm
    return BASE, struct.pack("<BH", cycle & 0xFF, tid) + mm.to_bytes(3, "little") + struct.pack("<bB", level, error)


def cycle_frames(cycle, t, ranges):
    frames = [range_frame(cycle, r) for r in ranges]
    frames.append((BASE + 1, struct.pack("<IBBH", cycle, len(ranges), 1, int(t * 1000) & 0xFFFF)))
    return frames


def table_bytes(entries):
    return b"".join(struct.pack("<Hiii", *e) for e in entries)


def transfer_frames(transfer, entries, upload=False):
    data = table_bytes(entries)
    crc = zlib.crc32(data) if entries else 0
    frames = []
    if upload:
        frames.append((BASE + 0x19, struct.pack("<BHIB", transfer, len(entries), crc, 0)))
    else:
        frames.append((BASE + 0x10, struct.pack("<BHIB", transfer, len(entries), crc, 1)))
    for seq in range((len(data) + 5) // 6):
        chunk = data[seq * 6:seq * 6 + 6].ljust(6, b"\0")
        frames.append((BASE + (0x1A if upload else 0x11), struct.pack("<H", seq & 0xFFFF) + chunk))
    if not upload:
        frames.append((BASE + 0x12, struct.pack("<BI", transfer, crc) + b"\0\0\0"))
    return frames


def can_records(frames, flags=0):
    body = b"".join(struct.pack("<BIB", flags, i, 8) + d for i, d in frames)
    return struct.pack("<H", BASE) + body


def candump_log(cycles, interface="can0"):
    lines = []
    for c, t, ranges in cycles:
        for i, d in cycle_frames(c, t, ranges):
            lines.append("(%010d.%06d) %s %03X#%s" % (1700000000 + int(t), int(t % 1 * 1e6), interface,
                                                     i, d.hex().upper()))
    return "\n".join(lines) + "\n"


def modbus_block(c, t, ranges):
    regs = [0] * 88
    regs[0:2] = [c >> 16, c & 0xFFFF]
    regs[2], regs[3] = len(ranges[:16]), 1
    ms = int(t * 1000)
    regs[4:6] = [ms >> 16 & 0xFFFF, ms & 0xFFFF]
    for k, (tid, mm, level, error) in enumerate(ranges[:16]):
        regs[8 + 5 * k:13 + 5 * k] = [tid, mm >> 16, mm & 0xFFFF, level & 0xFFFF, error]
    return struct.pack("<88H", *regs)


def main():
    sim = sys.argv[1]
    with open(os.path.join(sim, "drive.csv")) as f:
        drive = f.readlines()
    # Drive CSV: the simulator's own file, trimmed; then the docs' example forms.
    out("drive_csv", "simulated-40-rows.csv", "".join(drive[:41]))
    out("drive_csv", "crlf-bom-comments.csv",
        "\ufeff# unit 4, bay 3\r\n" + "".join(l.rstrip("\n") + "\r\n" for l in drive[:12]))
    out("drive_csv", "docs-example.csv",
        "# unit 4, bay 3, 2024-05-14\ncycle,time_s,transponder,range_m,level_db,error_code\n"
        "1,0.000,1,12.3456,-61.5,0\n1,0.000,2,30.0012,-70.0,0\n2,0.250,1,12.5013,-61.4,0\n"
        "2,0.250,2,0,-99.0,3\n3,,1,12.7,,0\n")
    out("drive_csv", "minimal.csv", "transponder,range_m,cycle\n7,1e3,-4\n")
    out("drive_csv", "extra-columns.csv",
        "operator, cycle ,transponder,range_m,notes\nanna,1,3,10.5,ok\nanna,2,3,10.75,\n")

    with open(os.path.join(sim, "site.toml")) as f:
        out("site_toml", "simulated.toml", f.read())
    out("site_toml", "docs-example.toml",
        '[site]\nname = "bay 3"\nantenna_height_m = 17.5      # H\ntransponder_height_m = 11.0\n'
        'tolerance_m = 0.15\nrange_sigma_m = 0.03\n\n[[transponder]]\nid = 1\nx_m = 0.0\n'
        'y_m = 0.0\nheight_m = 11.2\n\n[[transponder]]\nid = 2\ny_m = 0.0\n\n'
        '[calibration]\nrange_offset = "none"\nrange_scale = false\n')
    out("site_toml", "minimal.toml",
        "[site]\nantenna_height_m = 17\ntransponder_height_m = 11\ntolerance_m = 1e-1\n")

    out("daemon_config", "test-config.toml",
        '[bus]\nkind = "modbus-tcp"\nmodbus_host = "127.0.0.1"\nmodbus_port = 1502\n'
        'poll_interval_ms = 2\nreopen_min_ms = 20\nreopen_max_ms = 200\n[site]\n'
        'file = "/tmp/site.toml"\n[storage]\ndatabase = "/tmp/lprcal.db"\ncommit_interval_ms = 200\n'
        '[control]\nsocket = "/tmp/control.sock"\n[recording]\ncoverage_interval_s = 1\n')
    out("daemon_config", "socketcan.toml",
        '[bus]\nkind = "socketcan"\ncan_interface = "vcan0"\ncan_base_id = 0x300\n'
        'response_timeout_ms = 500\n[site]\nfile = "site.toml"\n[calibration]\n'
        'solver_threads = 2\nmove_tolerance_m = 0.05\n')
    out("daemon_config", "candump-rtu.toml",
        '[bus]\nkind = "candump"\ncandump_path = "drive.log"\ncandump_speed = 2.5\n'
        'serial_parity = "N"\nserial_baud = 115200\n[site]\nfile = "s.toml"\n'
        '[control]\nmax_clients = 4\nmax_request_bytes = 4096\nidle_timeout_s = 5\ngroup = "lprcal"\n')
    out("daemon_config", "overrides.txt",
        "bus.kind=socketcan\nbus.can_base_id=0x7E0\nbus.candump_speed=1e2\nbus.serial_parity=O\n"
        "control.max_clients=1024\nstorage.database=/var/lib/lprcal/x.db\n")

    cycles = read_cycles(os.path.join(sim, "drive.csv"), 4)
    out("candump", "simulated-4-cycles.log", candump_log(cycles))
    log = candump_log(cycles[:2], "vcan0").splitlines()
    out("candump", "padded-direction-fd-remote-error.log",
        "\n".join("%s  %s  %s R" % tuple(l.split(" ")) for l in log) + "\n"
        "(1700000001.000001) vcan0 301#R\n(1700000001.000002) vcan0 300##1" + "00" * 12 + "\n"
        "(1700000001.000003) vcan0 20000004#0000080000000000\n"
        "(1700000001.000004) vcan0 12345678#DEADBEEF\n\n"
        "(1700000001.000005) vcan0 300#01.05.00.0A.8C.00.C4.00\n"
        "(1700000001.000006) vcan0 301#0100000001000000_C\n")
    out("candump", "lost-cycle-end.log", "\n".join(candump_log(cycles).splitlines()[:-1][3:]) + "\n")

    frames = []
    for c, t, ranges in cycles:
        frames += cycle_frames(c, t, ranges)
    out("can_frames", "simulated-cycles.bin", can_records(frames))
    entries = [(i, 1000 * i - 50000, -37 * i, 11000 + i) for i in range(1, 21)]
    out("can_frames", "table-write-20.bin",
        can_records(transfer_frames(5, entries) + [(BASE + 0x14, bytes([9]) + b"\0" * 7)]))
    out("can_frames", "table-upload-3.bin",
        can_records(transfer_frames(7, entries[:3], upload=True)))
    out("can_frames", "abort-and-empty.bin",
        can_records(transfer_frames(1, []) + [(BASE + 0x13, bytes([1]) + b"\0" * 7)]))

    out("modbus_registers", "simulated-cycle.bin", modbus_block(*cycles[0]))
    out("modbus_registers", "no-cycle-yet.bin", b"\0" * 176)
    out("modbus_registers", "table-entries.bin",
        b"".join(struct.pack("<7H", e[0], *[(v >> s) & 0xFFFF for v in e[1:] for s in (16, 0)])
                 for e in entries[:5]))
    c, t, ranges = cycles[1]
    out("modbus_registers", "rejected-ranges.bin",
        modbus_block(c, t, [(r[0], 0xFFFFFF, -128, 2) for r in ranges]))

    out("control_request", "status.json", '{"v":1,"id":7,"cmd":"status"}\n')
    out("control_request", "record-start.json", '{"v":1,"cmd":"record-start","name":"north yard, 13 Dec"}\n')
    out("control_request", "import.json",
        '{"v":1,"cmd":"import","source":"d.csv","name":"d","csv":%s}\n'
        % ('"' + "".join(drive[:6]).replace("\n", "\\n") + '"'))
    out("control_request", "table.json",
        '{"v":1,"id":"x","cmd":"table","calibration":3,"format":"lpr2db","cell":2}\n')
    out("control_request", "write-force.json", '{"v":1,"cmd":"write","calibration":9,"force":true}\n')
    out("control_request", "bad-version.json", '{"v":2,"cmd":"status","id":[1,{"a":null}]}\n')


if __name__ == "__main__":
    main()
