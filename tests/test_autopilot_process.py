"""The SITL launcher's process handling, on real child processes that misbehave the ways autopilots do."""

from __future__ import annotations

import os
import stat
import sys
import time

import pytest

from jsbnav.autopilots.process import AutopilotError, AutopilotProcess, find_binary


def _script(tmp_path, name, body):
    path = tmp_path / name
    path.write_text(f"#!{sys.executable}\n{body}\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def test_find_binary_names_the_path_and_where_it_came_from(tmp_path):
    assert find_binary(None, "autopilot") is None and find_binary("", "autopilot", "$JSBNAV_TEST_BINARY") is None
    with pytest.raises(AutopilotError, match=r"nothere: no autopilot there \(from the command line\)"):
        find_binary(tmp_path / "nothere", "autopilot")
    plain = tmp_path / "plain"
    plain.write_text("")
    with pytest.raises(AutopilotError, match=r"plain: the autopilot is not executable \(from \$JSBNAV_TEST_BINARY\)"):
        find_binary(str(plain), "autopilot", "$JSBNAV_TEST_BINARY")
    good = _script(tmp_path, "good", "pass")
    assert find_binary(str(good), "autopilot", "$JSBNAV_TEST_BINARY") == good.resolve()


def test_a_binary_that_ignores_sigterm_is_killed_after_the_grace_period(tmp_path):
    binary = _script(tmp_path, "stubborn", "import signal, time\nsignal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
                                           "print('ready', flush=True)\ntime.sleep(600)")
    with AutopilotProcess("autopilot", [binary], cwd=tmp_path / "scratch", log_path=tmp_path / "ap.log") as ap:
        assert ap.wait_for_output("ready", timeout_s=30)
        started = time.monotonic()
        code = ap.stop(grace_s=0.5)
    assert code == -9  # SIGKILL: SIGTERM was ignored
    assert time.monotonic() - started >= 0.5  # it was given its grace period first
    with pytest.raises(ProcessLookupError):
        os.kill(ap.pid, 0)


def test_an_unexpected_exit_is_one_line_with_the_status_and_the_last_output(tmp_path):
    binary = _script(tmp_path, "crashing", "import sys\nfor i in range(10): print(f'line {i}')\nsys.exit(3)")
    ap = AutopilotProcess("autopilot", [binary], cwd=tmp_path / "scratch", log_path=tmp_path / "ap.log")
    try:
        ap.process.wait(timeout=30)
        with pytest.raises(AutopilotError) as err:
            ap.check()
        text = str(err.value)
        assert "\n" not in text
        assert "exit status 3" in text and str(binary) in text
        assert "line 5 | line 6 | line 7 | line 8 | line 9" in text and "line 4" not in text
        assert str(tmp_path / "ap.log") in text
        with pytest.raises(AutopilotError, match="exit status 3"):
            ap.wait_for_output("never printed", timeout_s=5)
    finally:
        ap.stop()
    ap.check()  # asked to stop: no error


def test_a_binary_that_cannot_start_is_an_autopilot_error(tmp_path):
    not_elf = tmp_path / "garbage"
    not_elf.write_bytes(b"\x00\x01garbage")
    not_elf.chmod(0o755)
    with pytest.raises(AutopilotError, match="cannot start the autopilot"):
        AutopilotProcess("autopilot", [not_elf], cwd=tmp_path / "scratch", log_path=tmp_path / "ap.log")


def test_free_instance_skips_an_instance_with_a_port_taken():
    """Only ports this test holds are taken, and only port 0 is free (binding it asks the kernel for
    any free port, which always succeeds): what each instance finds does not depend on what else runs
    on the machine. (A port next to an ephemeral one may be any other process's at any moment.)"""
    import socket

    from jsbnav.autopilots.process import free_instance, port_free

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as tcp, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        tcp.bind(("127.0.0.1", 0))
        tcp.listen()
        udp.bind(("127.0.0.1", 0))
        taken_tcp, taken_udp = tcp.getsockname()[1], udp.getsockname()[1]
        assert not port_free(taken_tcp, socket.SOCK_STREAM) and not port_free(taken_udp, socket.SOCK_DGRAM)
        assert port_free(0, socket.SOCK_STREAM) and port_free(0, socket.SOCK_DGRAM)
        ports = {0: [(taken_tcp, socket.SOCK_STREAM)],  # taken
                 1: [(0, socket.SOCK_DGRAM), (taken_udp, socket.SOCK_DGRAM)],  # its second port taken
                 2: [(0, socket.SOCK_STREAM), (0, socket.SOCK_DGRAM)],  # free
                 3: [(0, socket.SOCK_STREAM)]}  # free

        assert free_instance(ports.__getitem__, 4, "test") == 2  # the first free one
        assert free_instance(ports.__getitem__, 4, "test", start=3) == 3  # from start on
        assert free_instance(ports.__getitem__, 3, "test", start=1) == 2
        # round the count: from 3 on, 3 is taken here, then 0 and 1, then 2 is free
        assert free_instance({**ports, 3: ports[0]}.__getitem__, 4, "test", start=3) == 2
        with pytest.raises(AutopilotError, match="no test instance among 0..1 has its ports free"):
            free_instance(ports.__getitem__, 2, "test")


def _gone(pid: int) -> bool:
    """Ended: no such process, or a zombie (killed, waiting for whoever inherited it to reap it)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


# The watch has no period: it wakes on its pipe's end of file, which the kernel makes when jsbnav
# dies. What is left is the scheduler's delay for three processes (the watch, sh's kill, the child's
# end) on a machine whose cores are busy; a watch that does not fire leaves the child asleep for 600 s.
WATCH_DEADLINE_S = 10.0

_JSBNAV_STAND_IN = """
import sys, threading, time
from pathlib import Path
from jsbnav.autopilots.process import AutopilotProcess
binary, folder, from_thread = sys.argv[1], Path(sys.argv[2]), sys.argv[3] == "thread"
started = []
def start():
    started.append(AutopilotProcess("autopilot", [binary], cwd=folder / "scratch", log_path=folder / "ap.log"))
if from_thread:  # as a Dask worker's thread pool would; the thread has ended before jsbnav is killed
    t = threading.Thread(target=start)
    t.start()
    t.join()
else:
    start()
print(started[0].pid, started[0]._watch.process.pid, flush=True)
time.sleep(600)
"""


@pytest.mark.parametrize("started_from", ["main", "thread"])
def test_the_autopilot_dies_with_a_jsbnav_that_is_killed(tmp_path, started_from):
    """kill -9 of jsbnav leaves nothing of it to stop its autopilot: the watch does, and ends too.
    Started from a thread that has ended since, the autopilot lives on until then (a parent-death
    signal would have killed it with the thread)."""
    import signal
    import subprocess

    binary = _script(tmp_path, "stubborn", "import signal, time\nsignal.signal(signal.SIGTERM, signal.SIG_IGN)\ntime.sleep(600)")
    parent = subprocess.Popen([sys.executable, "-c", _JSBNAV_STAND_IN, str(binary), str(tmp_path), started_from],
                              stdout=subprocess.PIPE, text=True)
    child, watch = (int(pid) for pid in parent.stdout.readline().split())
    try:
        time.sleep(0.5)
        assert not _gone(child) and not _gone(watch)
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + WATCH_DEADLINE_S
        while not (_gone(child) and _gone(watch)) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert _gone(child), f"the autopilot outlived the jsbnav that started it by {WATCH_DEADLINE_S:g} s"
        assert _gone(watch), "the watch outlived its work"
    finally:
        for pid in (child, watch):
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)


def test_a_stopped_autopilot_releases_its_watch_and_so_does_one_that_ended_by_itself(tmp_path):
    sleeper = _script(tmp_path, "sleeper", "import time\ntime.sleep(600)")
    with AutopilotProcess("autopilot", [sleeper], cwd=tmp_path / "a", log_path=tmp_path / "a.log") as ap:
        watch = ap._watch.process
        assert watch.poll() is None
    assert watch.poll() == 0  # released: it read its line and ended without killing anything
    quitter = _script(tmp_path, "quitter", "pass")
    ap = AutopilotProcess("autopilot", [quitter], cwd=tmp_path / "b", log_path=tmp_path / "b.log")
    try:
        ap.process.wait(timeout=30)
        with pytest.raises(AutopilotError, match="exit status 0"):
            ap.check()
        assert ap._watch.process.poll() == 0
    finally:
        ap.stop()
