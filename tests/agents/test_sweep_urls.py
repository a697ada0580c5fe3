"""``sonarfollow sweep``'s storage URL: the README's ``postgresql://`` form on the sweep extra's
psycopg2, the URL from ``SONARFOLLOW_SWEEP_STORAGE``, the password from the URL, ``PGPASSWORD``
or ``~/.pgpass`` (libpq's own) against a real PostgreSQL server that demands one, no password
printed, parsed or not, and ``--best`` of a study that does not exist refused with nothing
created. Nothing mocked."""

from urllib.parse import quote

import optuna
import pytest
import sqlalchemy
from sqlalchemy.engine import make_url

from sonarfollow import cli
from sonarfollow.training import sweep as sw
from tests.agents.conftest import postgres_server
from tests.agents.test_sweep import write_sweep

pytestmark = pytest.mark.filterwarnings("ignore::optuna.exceptions.ExperimentalWarning")
STORAGE_ENV = sw.STORAGE_ENV
assert STORAGE_ENV == "SONARFOLLOW_SWEEP_STORAGE"  # the name the README gives
BAD_PORT = "postgresql://u:secret@host:notaport/db"
PASSWORD = "pg-secret@{x}:/% é"  # the server's: every character a URL or .pgpass must escape


@pytest.fixture(autouse=True)
def _no_libpq_defaults(monkeypatch, tmp_path):
    """No password, password file or storage from the developer's own environment."""
    for name in ("PGPASSWORD", "PGPASSFILE", "PGSERVICE", "PGSERVICEFILE", STORAGE_ENV):
        monkeypatch.delenv(name, raising=False)
    (tmp_path / "home").mkdir()
    monkeypatch.setenv("HOME", str(tmp_path / "home"))  # libpq's ~/.pgpass: none unless a test writes it


@pytest.fixture(scope="module")
def password_server():
    """A throwaway PostgreSQL server (conftest's) whose only login is ``postgres`` with
    PASSWORD (scram-sha-256, no trust): (host, port)."""
    with postgres_server("sonarfollow-pgauth-", auth="scram-sha-256", password=PASSWORD) as port:
        yield "127.0.0.1", port


def _sweep(*args: str) -> int:
    return cli.main(["sweep", *map(str, args)])


# -- the URL as SQLAlchemy gets it -----------------------------------------------------------------
@pytest.mark.parametrize("given, driver", [
    ("postgresql://user:pw@host/db", "postgresql+psycopg2"),  # the README's, as written
    ("postgres://user@host/db", "postgresql+psycopg2"),  # the alias SQLAlchemy 2 no longer knows
    ("postgresql+psycopg://user@host/db", "postgresql+psycopg"),  # an explicit driver stays
    ("postgresql+pg8000://user@host/db", "postgresql+pg8000"),
    ("sqlite:///runs/sweeps.db", "sqlite"),
])
def test_a_bare_postgresql_url_means_the_sweep_extras_psycopg2(given, driver, monkeypatch):
    monkeypatch.setenv("PGPASSWORD", "from-env")
    url = sw.storage_url(given)
    assert url.drivername == driver
    assert url.render_as_string(hide_password=False).split("://")[1] == given.split("://")[1]  # nothing else moves
    assert url.password == make_url(given).password  # PGPASSWORD not copied in: libpq reads it itself


def test_the_readme_url_reaches_the_server_on_psycopg2_not_an_import_error(tmp_path, capsys):
    pytest.importorskip("psycopg2", reason="psycopg2-binary (the sweep extra) is not installed")
    path = write_sweep(tmp_path, name="nodb")
    url = "postgresql://u@127.0.0.1:1/db"  # nothing listens on port 1: psycopg2 connects, and is refused
    for mode in ([], ["--best", tmp_path / "b.yaml"]):
        assert _sweep("--config", path, "--storage", url, "--runs-dir", tmp_path / "runs", *mode) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"sonarfollow sweep: error: cannot open the study storage {url}: OperationalError: "
                              "(psycopg2.OperationalError) connection to server at \"127.0.0.1\", port 1 failed"), err
        assert "Import" not in err and "psycopg'" not in err
    assert sqlalchemy.create_engine(sw.storage_url(url)).dialect.driver == "psycopg2"


# -- no password shown -----------------------------------------------------------------------------
@pytest.mark.parametrize("given, shown", [
    (BAD_PORT, "postgresql://u:***@host:notaport/db"),  # does not parse
    ("postgresql:/u:secret@host/db", "postgresql:/u:***@host/db"),  # does not parse either
    ("postgresql://u:secret@host/db", "postgresql://u:***@host/db"),
    ("postgresql://u:p@secret@host/db", "postgresql://u:***@host/db"),  # an unencoded @ in the password
    ("postgresql://u:p:secret@host:notaport/db", "postgresql://u:***@host:notaport/db"),  # and a :, unparsed
    ("postgresql://u@host/db?password=secret", "postgresql://u@host/db?password=***"),
    ("postgresql://u@host:notaport/db?sslmode=require&password=secret",
     "postgresql://u@host:notaport/db?sslmode=require&password=***"),
    ("postgresql://u@host:5432/db", "postgresql://u@host:5432/db"),
    ("sqlite:///runs/sweeps.db", "sqlite:///runs/sweeps.db"),
])
def test_no_password_is_shown_whether_or_not_the_url_parses(given, shown):
    assert sw._safe(given) == shown


def test_no_password_is_shown_inside_a_drivers_message():
    # the URL quoted back (SQLAlchemy 1.x's ArgumentError), a libpq connection string, quoted or not
    assert (sw._mask("Could not parse SQLAlchemy URL from string 'postgresql:/u:secret@h/db'")
            == "Could not parse SQLAlchemy URL from string 'postgresql:/u:***@h/db'")
    assert (sw._mask("invalid dsn: host=h password=secret user=u; password = 'se cr\\'et' dbname=d")
            == "invalid dsn: host=h password=*** user=u; password = *** dbname=d")
    text = 'connection to server at "::1", port 5432 failed: FATAL:  password authentication failed for user "u"'
    assert sw._mask(text) == text  # nothing else touched


def test_a_url_that_does_not_parse_is_refused_without_its_password(tmp_path, capsys):
    path = write_sweep(tmp_path, name="bad")
    for mode in ([], ["--best", tmp_path / "b.yaml"]):
        assert _sweep("--config", path, "--storage", BAD_PORT, "--runs-dir", tmp_path / "runs", *mode) == 2
        out, err = capsys.readouterr()
        assert "secret" not in out + err
        assert err.startswith("sonarfollow sweep: error: cannot open the study storage "
                              "postgresql://u:***@host:notaport/db: ValueError: "), err


# -- --best of a missing study ---------------------------------------------------------------------
def test_best_of_a_missing_study_is_refused_and_creates_nothing(tmp_path, capsys):
    path = write_sweep(tmp_path, name="none")
    runs, out = tmp_path / "runs", tmp_path / "best.yaml"
    assert _sweep("--config", path, "--best", out, "--runs-dir", runs) == 2
    assert capsys.readouterr().err == f"sonarfollow sweep: error: no study 'none' in sqlite:///{runs / 'sweeps.db'}\n"
    assert not runs.exists() and not out.exists()  # no sweeps.db, no sweep folder
    runs.mkdir()  # the runs folder there, no storage yet: still none made
    assert _sweep("--config", path, "--best", out, "--runs-dir", runs) == 2
    assert capsys.readouterr().err == f"sonarfollow sweep: error: no study 'none' in sqlite:///{runs / 'sweeps.db'}\n"
    assert list(runs.iterdir()) == [] and not out.exists()
    # a storage holding other studies only: refused the same, left as it was
    optuna.create_study(study_name="other", storage=f"sqlite:///{runs / 'sweeps.db'}")
    assert _sweep("--config", path, "--best", out, "--runs-dir", runs) == 2
    assert capsys.readouterr().err == f"sonarfollow sweep: error: no study 'none' in sqlite:///{runs / 'sweeps.db'}\n"
    assert optuna.get_all_study_names(f"sqlite:///{runs / 'sweeps.db'}") == ["other"]
    assert sorted(runs.iterdir()) == [runs / "sweeps.db"] and not out.exists()


def test_the_storage_url_may_come_from_the_environment(tmp_path, monkeypatch, capsys):
    db = tmp_path / "shared.db"
    monkeypatch.setenv(STORAGE_ENV, f"sqlite:///{db}")
    path = write_sweep(tmp_path, name="none")
    assert _sweep("--config", path, "--best", tmp_path / "b.yaml", "--runs-dir", tmp_path / "runs") == 2
    assert capsys.readouterr().err == f"sonarfollow sweep: error: no study 'none' in sqlite:///{db}\n"
    assert not db.exists() and not (tmp_path / "runs").exists()
    other = tmp_path / "x.db"
    assert _sweep("--config", path, "--best", tmp_path / "b.yaml", "--storage", f"sqlite:///{other}",
                  "--runs-dir", tmp_path / "runs") == 2
    assert capsys.readouterr().err == f"sonarfollow sweep: error: no study 'none' in sqlite:///{other}\n"  # it wins


def test_braces_in_a_url_are_its_own_not_optunas_template(tmp_path):
    db = tmp_path / "{study}.db"  # Optuna str.format's its URL ({SCHEMA_VERSION}): KeyError 'study' unescaped
    study = sw.open_study(sw.load_sweep(write_sweep(tmp_path, name="braces")), f"sqlite:///{db}")
    assert study.study_name == "braces" and db.is_file()


# -- a server that demands a password --------------------------------------------------------------
@pytest.mark.slow
def test_the_password_comes_from_the_url_pgpassword_or_pgpass_and_is_never_shown(
        tmp_path, password_server, monkeypatch, capsys):
    import psycopg2

    host, port = password_server
    con = psycopg2.connect(host=host, port=port, user="postgres", password=PASSWORD, dbname="postgres")
    con.autocommit = True
    with con.cursor() as cur:
        cur.execute("DROP DATABASE IF EXISTS sweep_urls")
        cur.execute("CREATE DATABASE sweep_urls")
    con.close()
    bare = f"postgresql://postgres@{host}:{port}/sweep_urls"  # no password: libpq's to find
    readme = f"postgresql://postgres:{quote(PASSWORD, safe='')}@{host}:{port}/sweep_urls"  # the README's form
    path, runs = write_sweep(tmp_path, name="auth", trials=1), tmp_path / "runs"
    said = []

    def sweep(*args) -> int:
        code = _sweep("--config", path, "--runs-dir", runs, *args)
        said.append("".join(capsys.readouterr()))
        return code

    # no password anywhere: the server refuses (so the ones below are what let the sweep in)
    assert sweep("--storage", bare, "--best", tmp_path / "b0.yaml") == 2
    assert f"cannot open the study storage {bare}: OperationalError: " in said[-1]
    assert "fe_sendauth: no password supplied" in said[-1]
    # the password in the URL: --best finds no study and creates no table; the sweep runs on it
    assert sweep("--storage", readme, "--best", tmp_path / "b0.yaml") == 2
    assert said[-1] == f"sonarfollow sweep: error: no study 'auth' in postgresql://postgres:***@{host}:{port}/sweep_urls\n"
    engine = sqlalchemy.create_engine(make_url(bare).set(drivername="postgresql+psycopg2", password=PASSWORD))
    assert sqlalchemy.inspect(engine).get_table_names() == []
    assert sweep("--storage", readme) == 0  # Optuna's engine, from the URL rendered for it, has the password
    assert "sweep auth: worker " in said[-1] and f" on postgresql://postgres:***@{host}:{port}/sweep_urls, 0/1" in said[-1]
    assert "studies" in sqlalchemy.inspect(engine).get_table_names()
    engine.dispose()
    # the URL from $SONARFOLLOW_SWEEP_STORAGE (the postgres:// alias), the password from $PGPASSWORD
    monkeypatch.setenv(STORAGE_ENV, bare.replace("postgresql://", "postgres://"))
    monkeypatch.setenv("PGPASSWORD", PASSWORD)
    assert sweep("--best", tmp_path / "b1.yaml") == 0, said[-1]
    assert "best trial 0 " in said[-1] and (tmp_path / "b1.yaml").is_file()
    # ... or from ~/.pgpass (host:port:database:user:password, : and \ escaped)
    monkeypatch.delenv("PGPASSWORD")
    pgpass = tmp_path / "home" / ".pgpass"
    pgpass.write_text(f"{host}:{port}:*:postgres:{PASSWORD.replace(chr(92), chr(92) * 2).replace(':', chr(92) + ':')}\n")
    pgpass.chmod(0o600)
    assert sweep("--storage", bare, "--best", tmp_path / "b2.yaml") == 0, said[-1]
    first = [(tmp_path / b).read_text().splitlines()[0] for b in ("b1.yaml", "b2.yaml")]
    assert first[0] == first[1] and first[0].startswith("# best of sweep auth: trial 0,")
    pgpass.unlink()
    assert sweep("--storage", bare, "--best", tmp_path / "b3.yaml") == 2  # the file was what let it in
    assert "no password supplied" in said[-1]
    for text in said:
        assert "pg-secret" not in text and quote(PASSWORD, safe="") not in text
