"""soclab's data layer: one database schema for participants and models.

Modules, one job each:

* :mod:`data.schema` — SQLAlchemy typed models (docs/design.md §6);
* :mod:`data.database` — the one database object a command opens: which database
  (``--db`` / ``$SOCLAB_DB`` / ``soclab.toml`` / ``data/soclab.sqlite``; simulations
  apart), parsed and checked once;
* :mod:`data.project` — the study's project file ``soclab.toml``, found upward;
* :mod:`data.db` — address parsing and connection settings (SQLite WAL, foreign keys,
  busy timeout; psycopg 3);
* :mod:`data.migrate` and ``data/migrations`` — Alembic schema versions;
* :mod:`data.preflight` — check a database or fail with one ``BadInput`` line;
* :mod:`data.recorder` — the recording API used by the app and the model;
* :mod:`data.writer` — the background thread that batches rows into the database;
* :mod:`data.lifecycle` — dead-session detection and resume;
* :mod:`data.read` — pandas DataFrames for analysis;
* :mod:`data.export` — CSV/Parquet export and its loader;
* :mod:`data.admin` — ``soclab db init | upgrade`` (its command line: ``soclab.cli.data``);
* :mod:`data.overview` — ``soclab db check | sessions | runs``;
* :mod:`data.bench` — recorder benchmark for ``soclab bench``;
* :mod:`data.pgtest` — a throw-away PostgreSQL server for tests.
"""
