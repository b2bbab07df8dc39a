"""The throw-away PostgreSQL server never outlives the test run that started it."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from soclab.data.pgtest import find_pg_bin


def listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.postgres
@pytest.mark.slow
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM])
def test_a_killed_owner_leaves_no_server_and_no_directory(tmp_path, how):
    if find_pg_bin() is None:
        pytest.skip("no PostgreSQL server binaries")
    code = (
        "import sys, time\n"
        "from soclab.data.pgtest import PgServer\n"
        "s = PgServer(); s.start()\n"
        "print(s.port, s.dir, flush=True)\n"
        "time.sleep(600)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    port_text, folder = proc.stdout.readline().split()
    port = int(port_text)
    assert listening(port) and Path(folder).is_dir()
    os.kill(proc.pid, how)  # no finally, no atexit: only the guard can clean up
    proc.wait(timeout=60)
    deadline = time.monotonic() + 90
    while listening(port) or Path(folder).exists():
        assert time.monotonic() < deadline, "the server or its directory outlived its owner"
        time.sleep(0.1)
