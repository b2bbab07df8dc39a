"""Alembic migration scripts for the soclab schema (run via :mod:`data.migrate`)."""
