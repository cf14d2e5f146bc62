"""The classroom on a real PostgreSQL server, not only SQLite.

A throwaway server is started from the machine's PostgreSQL binaries (``initdb`` + ``pg_ctl``,
found on PATH, in /usr/lib/postgresql/*/bin or MOTIONLAB_PG_BIN), listening only on a Unix
socket in a temporary directory; as root it runs as the ``postgres`` (or ``nobody``) user,
since PostgreSQL refuses to run as root. On it: the store's round trip (the same as on SQLite)
and the classroom app — join, upload gains, the background grading, the grades CSV — through
``postgresql+psycopg://``. Without PostgreSQL binaries the module is skipped with a loud
message (``apt-get install postgresql``).
"""

from __future__ import annotations

import csv
import glob
import io
import os
import pwd
import shutil
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from app import store as store_mod
from app.store import Store
from app.web.app import create_app
from app.web.settings import Settings
from tests.test_web_app import GAINS, QUICK, graded, instructor, join, upload
from tests.test_web_store import _round_trip


def _pg_bin() -> Path | None:
    env = os.environ.get("MOTIONLAB_PG_BIN")
    for d in [env, *sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True)]:
        if d and (Path(d) / "initdb").exists():
            return Path(d)
    found = shutil.which("initdb")
    return Path(found).resolve().parent if found else None


BIN = _pg_bin()
if BIN is None:
    msg = "*** POSTGRESQL TESTS SKIPPED: no initdb found (apt-get install postgresql) ***"
    print(f"\n{msg}\n", file=sys.stderr)
    pytest.skip(msg, allow_module_level=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def pg_url() -> Iterator[str]:
    assert BIN is not None
    base = Path(tempfile.mkdtemp(prefix="motionlab-pg-"))
    data, port = base / "data", _free_port()
    as_user: list[str] = []
    if os.geteuid() == 0:
        name = "postgres"
        try:
            pw = pwd.getpwnam(name)
        except KeyError:
            name, pw = "nobody", pwd.getpwnam("nobody")
        os.chown(base, pw.pw_uid, pw.pw_gid)
        as_user = ["runuser", "-u", name, "--"]

    def run(*args: str) -> None:
        cmd = [*as_user, *args]
        r = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"{' '.join(args)} failed:\n{r.stdout}\n{r.stderr}"

    run(str(BIN / "initdb"), "-D", str(data), "-U", "motionlab", "-A", "trust", "-E", "UTF8",
        "--no-sync")  # fmt: skip
    opts = f"-k {base} -p {port} -c listen_addresses='' -c fsync=off"
    run(str(BIN / "pg_ctl"), "-D", str(data), "-o", opts, "-l", str(base / "server.log"),
        "-w", "-t", "60", "start")  # fmt: skip
    for db in ("roundtrip", "classroom"):  # one database per test: no test waits on another's locks
        run(str(BIN / "createdb"), "-h", str(base), "-p", str(port), "-U", "motionlab", db)
    try:
        # a statement waiting over 30 s for a lock fails instead of hanging the suite
        yield f"postgresql+psycopg://motionlab@/{{db}}?host={base}&port={port}" + (
            "&options=-c%20lock_timeout%3D30000"
        )
    finally:
        run(str(BIN / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop")
        shutil.rmtree(base, ignore_errors=True)


def test_the_store_round_trip_on_postgresql(pg_url):
    pg_url = pg_url.format(db="roundtrip")
    s = Store(pg_url)
    assert s.engine.dialect.name == "postgresql"
    store_mod.meta.drop_all(s.engine)
    store_mod.meta.create_all(s.engine)
    _round_trip(s)
    with s.engine.connect() as c:  # the schema is PostgreSQL's own, made by Store on start
        tables = set(sa.inspect(c).get_table_names())
        assert c.execute(sa.text("SHOW lock_timeout")).scalar() == "30s"
    assert {t.name for t in store_mod.meta.sorted_tables} <= tables
    s.close()
    again = Store(pg_url)  # a restart: the schema exists, the data is there
    assert [c["code"] for c in again.classes()] == ["C-1"] and len(again.grades()) == 1
    again.close()


def test_the_classroom_grades_and_exports_on_postgresql(pg_url, tmp_path):
    pg_url = pg_url.format(db="classroom")  # an empty database: the app makes the schema
    (tmp_path / "quick.toml").write_text(QUICK)
    settings = Settings(
        database=pg_url,
        data_dir=tmp_path / "data",
        classes=(("ROBOT-1", "Robot control"),),
        assignments=(tmp_path / "quick.toml",),
    ).with_instructor("ada", "s3cret")
    application = create_app(settings)
    with TestClient(application):
        assert application.state.room.store.engine.dialect.name == "postgresql"
        c = join(application, "Pat on Postgres")
        r = upload(c, GAINS)
        assert r.status_code == 303, r.text
        row = graded(application, int(r.headers["location"].rsplit("/", 1)[1]))
        assert row["status"] == "graded" and row["score"] is not None
        text = instructor(application).get("/instructor/grades.csv?assignment=quick").text
        (mine,) = [
            t for t in csv.DictReader(io.StringIO(text)) if t["student"] == "Pat on Postgres"
        ]
        assert float(mine["best_score"]) == pytest.approx(row["score"], rel=1e-9)
        assert mine["attempts"] == "1"
