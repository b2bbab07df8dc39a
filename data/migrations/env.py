"""Alembic environment for soclab.

Two ways in:

* programmatically from :mod:`data.migrate`, which passes an open connection
  (already inside a transaction holding the migration lock) in
  ``config.attributes["connection"]``;
* from the command line, ``alembic -c data/alembic.ini upgrade head``. The
  database is then ``-x db=URL``, else ``sqlalchemy.url`` from the ini file, else
  ``$SOCLAB_DB``, else the project file ``soclab.toml``, else ``data/soclab.sqlite``
  under the working directory (``data.database.locate``).

Either way every migration of one invocation runs in one transaction (DDL is
transactional on both SQLite and PostgreSQL), so a failed upgrade leaves the
schema as it was.
"""

from __future__ import annotations

from logging.config import fileConfig

from alembic import context
from soclab.data import migrate
from soclab.data.database import locate
from soclab.data.db import make_engine, parse_url
from soclab.data.schema import Base
from sqlalchemy.engine import Connection

config = context.config
target_metadata = Base.metadata

if config.config_file_name is not None and config.attributes.get("connection") is None:
    fileConfig(config.config_file_name, disable_existing_loggers=False)


def _url_from_config() -> str:
    x_args = context.get_x_argument(as_dictionary=True)
    explicit = x_args.get("db") or config.get_main_option("sqlalchemy.url") or None
    return locate(explicit).url


def _run(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_offline() -> None:
    """Emit SQL to stdout (``alembic upgrade head --sql``)."""
    url = parse_url(_url_from_config())
    context.configure(
        url=url,
        target_metadata=target_metadata,
        literal_binds=True,
        render_as_batch=url.get_backend_name() == "sqlite",
        dialect_opts={"paramstyle": "named"},
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    """Migrate through a passed-in connection, or open one under the migration lock."""
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    url = parse_url(_url_from_config())
    migrate.prepare_target(url)
    engine = make_engine(url)
    try:
        with engine.connect() as conn, migrate.foreign_keys_off(conn):
            conn.execution_options(sqlite_immediate=True)
            with conn.begin():
                migrate.take_lock(conn)
                _run(conn)
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
