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


def test_find_binary_names_the_path_and_where_it_came_from(tmp_path, monkeypatch):
    monkeypatch.delenv("JSBNAV_TEST_BINARY", raising=False)
    assert find_binary(None, "JSBNAV_TEST_BINARY", "autopilot") is None
    with pytest.raises(AutopilotError, match=r"nothere: no autopilot there \(from the command line\)"):
        find_binary(tmp_path / "nothere", "JSBNAV_TEST_BINARY", "autopilot")
    plain = tmp_path / "plain"
    plain.write_text("")
    monkeypatch.setenv("JSBNAV_TEST_BINARY", str(plain))
    with pytest.raises(AutopilotError, match=r"plain: the autopilot is not executable \(from \$JSBNAV_TEST_BINARY\)"):
        find_binary(None, "JSBNAV_TEST_BINARY", "autopilot")
    good = _script(tmp_path, "good", "pass")
    monkeypatch.setenv("JSBNAV_TEST_BINARY", str(good))
    assert find_binary(None, "JSBNAV_TEST_BINARY", "autopilot") == good.resolve()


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


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_the_autopilot_dies_with_a_jsbnav_that_is_killed(tmp_path):
    """kill -9 of jsbnav leaves nothing to stop its autopilot: Linux kills it with its parent."""
    import signal
    import subprocess

    binary = _script(tmp_path, "stubborn", "import signal, time\nsignal.signal(signal.SIGTERM, signal.SIG_IGN)\ntime.sleep(600)")
    parent = subprocess.Popen([sys.executable, "-c", f"""
import sys, time
from pathlib import Path
from jsbnav.autopilots.process import AutopilotProcess
ap = AutopilotProcess("autopilot", [{str(binary)!r}], cwd=Path({str(tmp_path / "scratch")!r}), log_path=Path({str(tmp_path / "ap.log")!r}))
print(ap.pid, flush=True)
time.sleep(600)
"""], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    assert os.path.exists(f"/proc/{child}")
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        try:
            state = open(f"/proc/{child}/stat").read().rsplit(")", 1)[1].split()[0]
        except OSError:
            break  # gone (reaped by init)
        if state == "Z":
            break  # killed, waiting for init to reap it
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        pytest.fail("the autopilot outlived the jsbnav that started it")
