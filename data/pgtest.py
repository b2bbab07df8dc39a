"""A throw-away PostgreSQL server for tests and benchmarks (never for real data).

:class:`PgServer` runs ``initdb`` into a fresh temporary directory and starts the
server on a free TCP port on 127.0.0.1 with trust authentication; :meth:`stop`
shuts it down and deletes the directory. ``initdb`` refuses to run as root, so
as root the directory is given to the ``postgres`` system user and the server
binaries run through ``runuser -u postgres``.

A server must not outlive the process that started it, however that process ends
(a test run killed by SIGTERM or SIGKILL runs no ``finally``). So :meth:`start`
also starts a *guard*: a small process in a session of its own that holds the read
end of a pipe whose write end only the owner holds. When the owner exits, for any
reason, the pipe closes; the guard then stops the server (``pg_ctl -m immediate``)
and deletes its directory.

The binaries are looked up in ``$SOCLAB_PG_BIN``, then the newest
``/usr/lib/postgresql/*/bin``, then ``pg_ctl`` on ``PATH``.
"""

from __future__ import annotations

import os
import pwd
import shutil
import socket
import subprocess
import sys
import tempfile
import uuid
from pathlib import Path

from sqlalchemy import create_engine, text

SERVER_USER = "postgres"

#: The guard's program: wait for EOF on stdin (the owner is gone), then clean up.
_GUARD = """
import shutil, subprocess, sys
sys.stdin.buffer.read()
cmd = sys.argv[1:-1]
subprocess.run(cmd, capture_output=True, timeout=60, check=False)
shutil.rmtree(sys.argv[-1], ignore_errors=True)
"""


def find_pg_bin() -> Path | None:
    """The directory holding ``initdb`` and ``pg_ctl``, or None if there is none."""
    env = os.environ.get("SOCLAB_PG_BIN")
    candidates: list[Path] = [Path(env)] if env else []
    root = Path("/usr/lib/postgresql")
    if root.is_dir():
        versions = sorted(
            (p for p in root.iterdir() if p.name.split(".")[0].isdigit()),
            key=lambda p: float(p.name) if p.name.replace(".", "", 1).isdigit() else 0.0,
            reverse=True,
        )
        candidates += [v / "bin" for v in versions]
    on_path = shutil.which("pg_ctl")
    if on_path:
        candidates.append(Path(on_path).parent)
    for c in candidates:
        if (c / "initdb").exists() and (c / "pg_ctl").exists():
            return c
    return None


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PgServer:
    """One temporary PostgreSQL cluster; use :meth:`start` / :meth:`stop` or ``with``."""

    def __init__(self, bin_dir: Path | None = None) -> None:
        found = bin_dir or find_pg_bin()
        if found is None:
            raise FileNotFoundError("PostgreSQL server binaries (initdb, pg_ctl) not found")
        self.bin_dir = found
        self.port: int | None = None
        self.dir: Path | None = None
        self._as_root = os.geteuid() == 0
        self._guard: subprocess.Popen[bytes] | None = None

    @property
    def admin_url(self) -> str:
        """URL of the ``postgres`` database as the ``postgres`` superuser."""
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/postgres"

    def _as_server(self, cmd: list[str]) -> list[str]:
        return ["runuser", "-u", SERVER_USER, "--", *cmd] if self._as_root else cmd

    def _run(self, *args: str) -> subprocess.CompletedProcess[str]:
        cmd = self._as_server(list(args))
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)

    def start(self, attempts: int = 3) -> str:
        """Create and start the cluster; returns :attr:`admin_url`."""
        self.dir = Path(tempfile.mkdtemp(prefix="soclab-pg-"))
        if self._as_root:
            pw = pwd.getpwnam(SERVER_USER)
            os.chown(self.dir, pw.pw_uid, pw.pw_gid)
        data = self.dir / "data"
        res = self._run(
            str(self.bin_dir / "initdb"),
            "-D",
            str(data),
            "-A",
            "trust",
            "-U",
            "postgres",
            "-E",
            "UTF8",
            "--no-sync",
        )
        if res.returncode != 0:
            self._cleanup()
            raise RuntimeError(f"initdb failed: {res.stderr.strip() or res.stdout.strip()}")
        last = ""
        for _ in range(attempts):
            self.port = free_port()
            opts = (
                f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1 "
                "-c fsync=off -c synchronous_commit=off -c full_page_writes=off "
                "-c max_connections=200"
            )
            res = self._run(
                str(self.bin_dir / "pg_ctl"),
                "-D",
                str(data),
                "-o",
                opts,
                "-l",
                str(self.dir / "server.log"),
                "-w",
                "-t",
                "60",
                "start",
            )
            if res.returncode == 0:
                self._start_guard()
                return self.admin_url
            last = res.stderr.strip() or res.stdout.strip()
        self._cleanup()
        raise RuntimeError(f"pg_ctl start failed: {last}")

    def _stop_command(self, mode: str) -> list[str]:
        assert self.dir is not None
        return [str(self.bin_dir / "pg_ctl"), "-D", str(self.dir / "data"), "-m", mode, "stop"]

    def _start_guard(self) -> None:
        """The process that stops the server once this one exits (see module docstring)."""
        assert self.dir is not None
        self._guard = subprocess.Popen(
            [
                sys.executable,
                "-c",
                _GUARD,
                *self._as_server(self._stop_command("immediate")),
                str(self.dir),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # a signal to the test run's process group spares it
        )

    def stop(self) -> None:
        """Stop the server and delete its directory."""
        if self.dir is None:
            return
        self._run(*self._stop_command("fast"))
        self._cleanup()
        if self._guard is not None:
            assert self._guard.stdin is not None
            self._guard.stdin.close()  # nothing left to do: it finds the server stopped
            self._guard.wait(timeout=60)
            self._guard = None

    def _cleanup(self) -> None:
        if self.dir is not None:
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir = None

    def __enter__(self) -> PgServer:
        self.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()


def create_database(admin_url: str, prefix: str = "soclab_test") -> str:
    """Create a fresh, uniquely named database on the server; returns its URL."""
    from soclab.data.db import parse_url

    admin = parse_url(admin_url)
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    engine = create_engine(admin, isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
    finally:
        engine.dispose()
    return admin.set(database=name).render_as_string(hide_password=False)


def drop_database(admin_url: str, url: str) -> None:
    """Drop a database made by :func:`create_database`, disconnecting its clients."""
    from soclab.data.db import parse_url

    name = parse_url(url).database
    engine = create_engine(parse_url(admin_url), isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    finally:
        engine.dispose()
