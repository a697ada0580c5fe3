"""A throwaway PostgreSQL server for the sweep tests: Debian's ``postgresql`` binaries, a
cluster in a temporary folder, TCP on a free port of 127.0.0.1, stopped at the end of the
session. Skipped (with the reason) only where the binaries are absent; CI installs them."""

import contextlib
import glob
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time

import pytest


def _pg_bin() -> str | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return os.path.dirname(found[-1]) if found else None


def _user() -> dict:
    """initdb and postgres refuse to run as root: as root, run them as the ``postgres`` user
    (set in the child itself, so that signals reach the server and not a wrapper)."""
    return {"user": "postgres", "group": "postgres", "extra_groups": []} if os.geteuid() == 0 else {}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def postgres_server(prefix: str, auth: str = "trust", password: str | None = None, extra: tuple[str, ...] = ()):
    """A throwaway PostgreSQL cluster in a temporary folder, serving TCP on a free port of
    127.0.0.1 until the block ends: yields the port. ``auth``: initdb's ``--auth`` (with
    ``password`` the ``postgres`` login's, then required to connect)."""
    bindir = _pg_bin()
    if bindir is None:
        pytest.skip("PostgreSQL server binaries absent (/usr/lib/postgresql/*/bin; Debian package postgresql)")
    psycopg2 = pytest.importorskip("psycopg2", reason="psycopg2-binary (the sweep extra) is not installed")
    root = tempfile.mkdtemp(prefix=prefix)
    data, sock, pwfile = os.path.join(root, "data"), os.path.join(root, "sock"), os.path.join(root, "pw")
    os.mkdir(sock)
    initdb = [f"{bindir}/initdb", "-D", data, "-U", "postgres", f"--auth={auth}", "-E", "UTF8"]
    if password is not None:
        with open(pwfile, "w") as fh:
            fh.write(password)
        initdb.append(f"--pwfile={pwfile}")
    if os.geteuid() == 0:
        for p in (root, sock) + ((pwfile,) if password is not None else ()):
            shutil.chown(p, "postgres")
    port = _free_port()
    subprocess.run(initdb, check=True, capture_output=True, text=True, cwd=root, **_user())
    log = open(os.path.join(root, "server.log"), "w")
    server = subprocess.Popen([f"{bindir}/postgres", "-D", data, "-h", "127.0.0.1", "-p", str(port), "-k", sock,
                               "-c", "fsync=off", *extra], stdout=log, stderr=subprocess.STDOUT, cwd=root, **_user())
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                psycopg2.connect(host="127.0.0.1", port=port, user="postgres", password=password,
                                 dbname="postgres").close()
                break
            except psycopg2.OperationalError:
                if server.poll() is not None or time.monotonic() > deadline:
                    log.flush()
                    raise RuntimeError("the test PostgreSQL server did not start:\n"
                                       + open(os.path.join(root, "server.log")).read()) from None
                time.sleep(0.2)
        yield port
    finally:
        server.send_signal(signal.SIGINT)  # PostgreSQL's fast shutdown: clients still connected are dropped
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        log.close()
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="session")
def postgres_url():
    with postgres_server("sonarfollow-pg-", extra=("-c", "max_connections=50")) as port:
        yield f"postgresql+psycopg2://postgres@127.0.0.1:{port}/postgres"
