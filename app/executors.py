"""Where the Monte Carlo runs of a replay execute: ``--executor local|dask://HOST:PORT``.

A replay hands its runs to a :class:`concurrent.futures.Executor` (:func:`app.replay.replay`,
the per-run work is :func:`app.replay.run_one`). This module turns the ``--executor`` text into
one:

- ``local`` (the default): a process pool on this machine (``--workers K`` processes, the
  "spawn" start method: the parent's threads, numba's, h5py's, must not be forked locked);
- ``dask://HOST:PORT``: a Dask cluster's scheduler (``dask scheduler`` and ``dask worker``,
  docs/cluster.md). A :class:`distributed.Client` is used through its ``concurrent.futures``
  face (:meth:`distributed.Client.get_executor`): Dask does the scheduling, and re-runs on
  another worker a run whose worker was lost (results are pure functions of the seeds, so the
  numbers do not change).

The flight file is read by the workers from its path: on a cluster it must be on a path every
worker can read (a shared folder at the same path); :meth:`DaskExecutor.check_flight` says so in
one line before any run starts. Dask is an optional dependency (``pip install "flightnav[cluster]"``).
"""

from __future__ import annotations

import multiprocessing
import re
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path

#: The ``--executor`` forms.
SPEC_HELP = "local or dask://HOST:PORT"
#: Seconds to wait for the scheduler to answer, and for its first worker.
CONNECT_TIMEOUT_S = 10.0

_DASK = re.compile(r"^dask://(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(?P<port>\d{1,5})$")


class ExecutorError(Exception):
    """The executor cannot be made or used; the message is one line naming the problem and the fix."""


def parse_spec(spec: str) -> tuple[str, str | None]:
    """``("local", None)`` or ``("dask", "tcp://HOST:PORT")`` from an ``--executor`` text.

    Raises
    ------
    ExecutorError
        Neither form (one line, with the forms allowed).
    """
    text = str(spec).strip()
    if text == "local":
        return "local", None
    m = _DASK.match(text)
    if m and 0 < int(m["port"]) < 65536:
        return "dask", f"tcp://{m['host']}:{int(m['port'])}"
    if text.startswith(("tcp://", "tls://")) or re.match(r"^[\w.-]+:\d+$", text):
        hint = f"write dask://{text.split('://')[-1]}"
    elif text.startswith("dask://"):
        hint = "give the scheduler's host and port, e.g. dask://10.0.0.5:8786 (the port 'dask scheduler' prints)"
    else:
        hint = "use local (this machine's processes) or dask://HOST:PORT (a 'dask scheduler', docs/cluster.md)"
    raise ExecutorError(f"--executor {text!r}: not {SPEC_HELP}; {hint}")


def make_executor(spec: str | Executor, workers: int = 1, *, timeout_s: float = CONNECT_TIMEOUT_S) -> tuple[Executor, bool]:
    """The executor of ``--executor spec``, and whether the caller owns it (must shut it down).

    Parameters
    ----------
    spec : str or concurrent.futures.Executor
        ``"local"``, ``"dask://HOST:PORT"``, or an executor of the caller's (returned as is,
        not owned).
    workers : int
        Processes of the local pool (a Dask cluster has its own workers).
    timeout_s : float
        Seconds to wait for the Dask scheduler and for at least one of its workers.

    Returns
    -------
    (executor, owned)
        ``owned`` True: the caller calls ``executor.shutdown()`` when done (for Dask this
        closes the connection; the cluster keeps running).

    Raises
    ------
    ExecutorError
        A bad spec, Dask not installed, an unreachable scheduler, a scheduler without workers,
        or workers running another flightnav version (one line each, with the fix).
    """
    if isinstance(spec, Executor):
        return spec, False
    kind, address = parse_spec(spec)
    if kind == "local":
        return ProcessPoolExecutor(max_workers=max(1, int(workers)), mp_context=multiprocessing.get_context("spawn")), True
    return DaskExecutor.connect(address, spec, timeout_s), True


def _worker_version() -> str:
    from flightnav.app.run import flightnav_version

    return flightnav_version()


def _can_read(path: str) -> str:
    """"" if this process can open ``path`` for reading, else why not (runs on a worker)."""
    try:
        with open(path, "rb") as f:
            f.read(8)
        return ""
    except OSError as exc:
        return exc.strerror or type(exc).__name__


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


try:  # distributed is optional: without it, DaskExecutor.connect says how to get it
    from distributed.cfexecutor import ClientExecutor as _ClientExecutor
except ImportError:  # pragma: no cover - exercised only without the cluster extra
    _ClientExecutor = Executor


class DaskExecutor(_ClientExecutor):
    """A :class:`distributed.Client` as a :class:`concurrent.futures.Executor` that owns its client.

    ``submit`` is Dask's (tasks not "pure": two submissions are two runs); ``shutdown`` also
    accepts ``cancel_futures`` (as :meth:`ProcessPoolExecutor.shutdown`) and closes the client.
    """

    def __init__(self, client, spec: str):
        super().__init__(client, pure=False)
        self.client = client
        self.spec = spec

    @classmethod
    def connect(cls, address: str, spec: str, timeout_s: float = CONNECT_TIMEOUT_S) -> DaskExecutor:
        try:
            import distributed
        except ImportError:
            raise ExecutorError(f"--executor {spec}: Dask is not installed here; "
                                'pip install "flightnav[cluster]" (or "dask[distributed]")') from None
        try:
            client = distributed.Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(f"--executor {spec}: no Dask scheduler answers at {address} within {timeout_s:g} s "
                                f"({_first_line(exc)}); start one there with 'dask scheduler' "
                                "or give the host and port it prints") from None
        try:
            try:
                client.wait_for_workers(1, timeout=timeout_s)
            except (TimeoutError, OSError):
                raise ExecutorError(f"--executor {spec}: the scheduler at {address} has no worker after {timeout_s:g} s; "
                                    f"start some with 'dask worker {address}' (docs/cluster.md)") from None
            mine = _worker_version()
            try:
                theirs = client.run(_worker_version)
            except Exception as exc:  # a worker that cannot import flightnav fails to unpickle the function
                raise ExecutorError(f"--executor {spec}: a worker cannot run flightnav ({_first_line(exc)}); "
                                    f"install flightnav {mine} in every worker's environment") from None
            other = {w: v for w, v in theirs.items() if v != mine}
            if other:
                w, v = next(iter(other.items()))
                raise ExecutorError(f"--executor {spec}: {len(other)} worker(s) run flightnav {v} (e.g. {w}), this is {mine}; "
                                    f"install flightnav {mine} on every worker")
        except BaseException:
            client.close()
            raise
        return cls(client, spec)

    def check_flight(self, flight_path) -> str:
        """The flight's absolute path, once every worker can read it there.

        Raises
        ------
        ExecutorError
            Some worker cannot (one line: which, why, and the fix).
        """
        path = str(Path(flight_path).resolve())
        try:
            answers = self.client.run(_can_read, path)
        except Exception as exc:
            raise ExecutorError(f"--executor {self.spec}: cannot ask the workers about {path} ({_first_line(exc)}); "
                                "check that the workers are running") from None
        bad = {w: why for w, why in answers.items() if why}
        if bad:
            w, why = next(iter(bad.items()))
            raise ExecutorError(f"--executor {self.spec}: {len(bad)} of {len(answers)} worker(s) cannot read {path} "
                                f"(e.g. {w}: {why}); put the flight on a folder every worker mounts at the same path "
                                "(docs/cluster.md)")
        return path

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        try:
            super().shutdown(wait=wait and not cancel_futures)
        finally:
            self.client.close()
