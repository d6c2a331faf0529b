"""Where tuning studies live: an Optuna storage from a URL, checked before any work.

- a file path (default ``runs/tuning/studies.db``): an SQLite database, for several worker
  processes on one machine; a path ending ``.journal`` is Optuna's journal file instead;
- ``sqlite:///PATH``, ``postgresql://...``, ``mysql://...``: a database (SQLAlchemy URL);
  a database server lets workers on several machines join one study;
- ``grpc://HOST:PORT``: Optuna's gRPC storage proxy (``scripts/tune.py --serve``), which
  serves one machine's storage to workers on others.

A database storage keeps a heartbeat of each running trial: a trial whose worker died
(no heartbeat for ``GRACE_PERIOD_S``) is marked failed, never counted as a result, and its
parameters are tried again once (``RetryHeartbeatStaleTrialCallback``); Optuna skips a
running trial that has no heartbeat yet, so a worker killed in the instant between making its
trial and its first beat leaves that trial running (and counted in the budget) until it is
failed by hand (``optuna.Study.tell(number, state=FAIL)``). An unreachable storage is a
``StorageError`` naming it within ``CONNECT_TIMEOUT_S``.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from urllib.parse import urlsplit

import optuna
from optuna.storages.journal import JournalFileBackend

from cf_core.network import host_port

DEFAULT_STORAGE = Path("runs") / "tuning" / "studies.db"
CONNECT_TIMEOUT_S = 5.0
HEARTBEAT_S = 5
GRACE_PERIOD_S = 20
DATABASE_SCHEMES = ("sqlite", "postgresql", "mysql")
# what a worker sees when another made the new database's tables at the same instant
SCHEMA_RACES = ("already exists", "UNIQUE constraint failed: alembic_version")


class StorageError(ValueError):
    """A storage that cannot be opened or reached (one line, naming it)."""


def open_storage(url: str | None) -> optuna.storages.BaseStorage:
    """The storage ``url`` names (None: the default SQLite file), reached or refused."""
    if url is None or "://" not in url:
        path = Path(url) if url else DEFAULT_STORAGE
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise StorageError(f"cannot make the folder of {path}: {error}") from None
        if path.suffix != ".journal":
            return database(f"sqlite:///{path}")
        try:
            backend = JournalFileBackend(str(path))
        except OSError as error:
            raise StorageError(f"cannot open the journal file {path}: {error}") from None
        return optuna.storages.JournalStorage(backend)
    scheme = urlsplit(url).scheme
    if scheme == "grpc":
        return grpc_storage(url)
    if scheme.split("+")[0] not in DATABASE_SCHEMES:
        raise StorageError(
            f"unknown storage '{url}' (a file path, sqlite:///PATH, "
            "postgresql://..., mysql://... or grpc://HOST:PORT)"
        )
    return database(url)


def database(url: str, attempts: int = 3) -> optuna.storages.BaseStorage:
    """A database storage with trial heartbeats, connected (or a StorageError). Workers
    that open a new database at once race to make its tables: the loser tries again."""
    scheme = urlsplit(url).scheme
    for attempt in range(attempts):
        try:
            with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna 5
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return optuna.storages.RDBStorage(
                    url,
                    engine_kwargs=connect_timeout(scheme),
                    heartbeat_interval=HEARTBEAT_S,
                    grace_period=GRACE_PERIOD_S,
                    heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(
                        max_retry=1
                    ),
                )
        except Exception as error:  # noqa: BLE001 (SQLAlchemy raises many kinds; one line)
            if any(race in str(error) for race in SCHEMA_RACES) and attempt + 1 < attempts:
                time.sleep(0.5)
                continue
            reason = str(error).splitlines()[0] if str(error) else type(error).__name__
            raise StorageError(f"cannot reach the storage {url}: {reason}") from None
    raise AssertionError("unreachable")


def connect_timeout(scheme: str) -> dict:
    """SQLAlchemy engine options that bound the connection attempt."""
    if scheme.startswith("sqlite"):
        return {"connect_args": {"timeout": CONNECT_TIMEOUT_S}}
    return {"connect_args": {"connect_timeout": int(CONNECT_TIMEOUT_S)}}


def grpc_storage(url: str) -> optuna.storages.BaseStorage:
    """A client of the gRPC storage proxy at ``url``, once it answers."""
    import grpc

    try:
        host, port = host_port(urlsplit(url).netloc, "127.0.0.1")
    except ValueError as error:
        raise StorageError(f"bad storage URL '{url}': {error}") from None
    channel = grpc.insecure_channel(f"{host}:{port}")
    try:
        grpc.channel_ready_future(channel).result(timeout=CONNECT_TIMEOUT_S)
    except grpc.FutureTimeoutError:
        raise StorageError(
            f"no storage proxy answers at {url} within {CONNECT_TIMEOUT_S:g} s"
        ) from None
    finally:
        channel.close()
    return optuna.storages.GrpcStorageProxy(host=host, port=port)


def serve(storage: optuna.storages.BaseStorage, address: str) -> None:
    """Serve ``storage`` to workers on other machines at ``address`` (HOST:PORT) until
    stopped."""
    host, port = host_port(address, "127.0.0.1")
    optuna.storages.run_grpc_proxy_server(storage, host=host, port=port)
