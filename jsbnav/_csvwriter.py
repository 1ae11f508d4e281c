"""The samples table's columns, and the helper process that turns packed rows into CSV text.

Formatting a row of 19 doubles with ``repr`` costs several microseconds of Python, as much as
everything else the simulation loop does per sample together, and JSBSim holds the interpreter
while it runs. So the loop only packs each row into 8-byte binary fields (a fraction of a
microsecond) and a helper process, on the other core, formats and writes them:

    python -m jsbnav._csvwriter PATH   < packed rows on stdin

The helper ignores SIGINT and SIGTERM (Ctrl-C reaches the whole process group): it writes every
row it was sent and exits when its input closes, so an interrupted run keeps its table whole.
This module imports nothing heavy, so the helper starts in a few tens of milliseconds.
"""

from __future__ import annotations

import signal
import struct
import sys

# (name, struct code, text format), in the table's order. "d": a double written with repr (the
# shortest text that reads back to the same double); "B"/"?": small integers and flags.
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("time_s", "d", "%r"),
    ("true_ground_speed_mps", "d", "%r"),
    ("measured_ground_speed_mps", "d", "%r"),
    ("error_mps", "d", "%r"),
    ("failure_indicator", "B", "%d"),
    ("mean_jump_mps", "d", "%r"),
    ("variance_state", "B", "%d"),
    ("variance_m2ps2", "d", "%r"),
    ("fluctuation_mps", "d", "%r"),
    ("failure_scheduled", "?", "%d"),
    ("variance_scheduled", "?", "%d"),
    ("true_v_north_mps", "d", "%r"),
    ("true_v_east_mps", "d", "%r"),
    ("true_v_down_mps", "d", "%r"),
    ("true_course_deg", "d", "%r"),
    ("true_latitude_deg", "d", "%r"),
    ("true_longitude_deg", "d", "%r"),
    ("true_altitude_m", "d", "%r"),
    ("true_altitude_msl_m", "d", "%r"),
)

ROW = struct.Struct("<" + "".join(code for _, code, _ in COLUMNS))
HEADER = ",".join(name for name, _, _ in COLUMNS) + "\n"
ROW_FORMAT = ",".join(fmt for _, _, fmt in COLUMNS) + "\n"
ROWS_PER_READ = 512


def format_rows(packed: bytes) -> str:
    """CSV lines for a whole number of packed rows."""
    fmt = ROW_FORMAT
    return "".join([fmt % row for row in ROW.iter_unpack(packed)])


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if len(argv) != 1:
        print("usage: python -m jsbnav._csvwriter PATH < packed rows", file=sys.stderr)
        return 2
    source = sys.stdin.buffer
    pending = b""
    with open(argv[0], "w", encoding="ascii", newline="\n") as out:
        out.write(HEADER)
        out.flush()
        while True:
            chunk = source.read1(ROW.size * ROWS_PER_READ) if hasattr(source, "read1") else source.read(ROW.size * ROWS_PER_READ)
            if not chunk:
                break
            pending += chunk
            whole = len(pending) - len(pending) % ROW.size
            if whole:
                out.write(format_rows(pending[:whole]))
                out.flush()  # a reader (or a crash) sees every row the run has handed over
                pending = pending[whole:]
    if pending:
        print(f"jsbnav._csvwriter: input ended inside a row ({len(pending)} of {ROW.size} bytes)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
