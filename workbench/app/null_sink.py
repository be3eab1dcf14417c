"""A PulseAudio null sink for machines with no sound device (CI, Xvfb, containers).

QtMultimedia plays through PulseAudio (or PipeWire's Pulse server). Where there is no
server, `start_null_sink` starts a private `pulseaudio` daemon whose only sink is a
`module-null-sink`: audio is really played, paced in real time by the server, and
thrown away, so the audio clock (`AudioClock`) runs exactly as on a desktop. The test
suite starts one for the whole run (tests/conftest.py); `pianocg snapshot` and the
benchmarks need none (they do not play sound).

It only ever stops the daemon it started (by its pid), and never touches a server the
user runs.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass
class NullSink:
    """A running private PulseAudio server: its runtime dir, server address, process."""

    runtime_dir: Path
    server: str
    process: subprocess.Popen | None
    started: bool  # False when a server was already there (then nothing is stopped)

    def stop(self) -> None:
        """Stop the daemon this module started (none when it found a server running)."""
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
        if self.started:
            shutil.rmtree(self.runtime_dir, ignore_errors=True)


def server_running(env: dict | None = None) -> bool:
    """Whether a Pulse server (PulseAudio or PipeWire-Pulse) answers with this environment."""
    pactl = shutil.which("pactl")
    if pactl is None:
        return False
    try:
        r = subprocess.run([pactl, "info"], env=env or os.environ, capture_output=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def start_null_sink(timeout_s: float = 10.0) -> NullSink | None:
    """Make sure a Pulse server with a sink answers in this process's environment.

    A server already there is used as it is. Otherwise a private `pulseaudio` starts with
    one null sink (48 kHz stereo) and `PULSE_SERVER`/`XDG_RUNTIME_DIR` point at it. None
    when PulseAudio is not installed or does not come up (the app then falls back to its
    timer clock and says so)."""
    if server_running():
        return NullSink(Path(os.environ.get("XDG_RUNTIME_DIR", "/tmp")), os.environ.get("PULSE_SERVER", ""),
                        None, False)
    exe = shutil.which("pulseaudio")
    if exe is None:
        return None
    rt = Path(tempfile.mkdtemp(prefix="pianocg-pulse-"))
    sock = rt / "native"
    env = dict(os.environ, XDG_RUNTIME_DIR=str(rt), HOME=str(rt), PULSE_RUNTIME_PATH=str(rt))
    cmd = [exe, "-n", "--daemonize=no", "--exit-idle-time=-1", "--use-pid-file=no",
           "--disable-shm=yes", "--log-target=stderr", "--log-level=error",
           "-L", f"module-native-protocol-unix auth-anonymous=1 socket={sock}",
           "-L", "module-null-sink sink_name=pianocg_null rate=48000 channels=2 "
                 "sink_properties=device.description=Null-Output",
           "-L", "module-always-sink"]
    if os.geteuid() == 0:
        cmd.insert(1, "--system=no")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    server = f"unix:{sock}"
    deadline = time.monotonic() + timeout_s
    probe = dict(env, PULSE_SERVER=server)
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            shutil.rmtree(rt, ignore_errors=True)
            return None
        if sock.exists() and server_running(probe):
            os.environ["PULSE_SERVER"] = server
            os.environ["XDG_RUNTIME_DIR"] = str(rt)
            return NullSink(rt, server, proc, True)
        time.sleep(0.1)
    proc.terminate()
    shutil.rmtree(rt, ignore_errors=True)
    return None
