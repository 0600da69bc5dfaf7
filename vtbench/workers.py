"""The worker-process pool that evaluation and collection share.

Each worker process builds a *handler* once (``setup()``: the agent and its envs, or the collection
config and its envs), then runs the items the main process sends it, one at a time, and sends back
each result. One pipe and one item in flight per worker, so a worker that dies (segfault, OOM kill,
``os._exit``) is known together with the item it was running instead of hanging the run, as
``multiprocessing.Pool`` does (it also respawns a worker whose start fails, forever). A lost item is
retried on a fresh worker (``retries`` times, once by default) and then either yielded as
:class:`Lost` or raised as :class:`WorkerDied`.

Each worker's stderr (fd 2) goes to a log file that the pool reads when the worker ends: a worker
that dies is reported with the tail of what it printed (a Python traceback, or the C stack dump
:mod:`faulthandler` writes on a segfault); a worker that ends normally has its log copied to the
main process's stderr, so its warnings are not lost.

Start methods: ``forkserver`` (where available, else ``spawn``) starts workers from a clean
process, never a fork of a parent whose renderer threads are live. Both re-run the main script in
every worker to find the functions it defines, so a script that starts the pool needs the
``if __name__ == "__main__":`` guard; :func:`check_main_guard` raises before any worker starts when
the call comes from unguarded top-level code (the workers would each start the run again and die).

Interruption: while :func:`interrupt_on_signals` is active, SIGTERM and SIGINT raise
``KeyboardInterrupt`` in the main thread; workers ignore SIGINT (Ctrl-C reaches the whole process
group) and the pool terminates them when its generator is closed by an exception.
"""

from __future__ import annotations

import ast
import collections
import contextlib
import itertools
import multiprocessing as mp
import os
import shutil
import signal
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
STDERR_TAIL_LINES = 25


class WorkerDied(RuntimeError):
    """A worker process died while running an item (the pool was asked to raise on a loss)."""


class UnguardedMainError(RuntimeError):
    """The pool was started from top-level code of a main script without the main guard."""


class ItemFailed(Exception):
    """The handler raised in a worker: the item, the worker's traceback text and the exception
    (``None`` when it could not be pickled back); ``setup`` when building the handler raised."""

    def __init__(self, item: Any, key: str, tb: str, exc: BaseException | None, setup: bool):
        what = "the worker could not start" if setup else f"{key} failed in a worker process"
        super().__init__(f"{what}:\n{tb}")
        self.item, self.key, self.traceback, self.exception, self.setup = item, key, tb, exc, setup


@dataclass(frozen=True)
class Lost:
    """An item whose worker died on every try: why the last one died, and how many tried."""

    item: Any
    reason: str
    attempts: int


@dataclass(frozen=True)
class PoolConfig:
    """How the pool runs: ``workers`` processes started with ``start_method`` (forkserver falls
    back to spawn where it is missing); ``preload``: modules the forkserver imports once for all
    workers; ``retries``: fresh workers a lost item gets; ``on_lost``: ``"record"`` yields
    :class:`Lost`, ``"raise"`` raises :class:`WorkerDied`; ``noun`` names an item in messages."""

    workers: int = 2
    start_method: str = "forkserver"
    preload: tuple[str, ...] = ("vtbench",)
    retries: int = 1
    on_lost: str = "record"
    noun: str = "item"


def single_thread() -> None:
    """One BLAS/OpenMP thread per worker: N workers on N cores, not N x cores threads."""
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def start_context(method: str):
    """The multiprocessing context of ``method``; ``spawn`` where ``method`` is not available."""
    try:
        return mp.get_context(method)
    except ValueError:
        return mp.get_context("spawn")


class Retries:
    """Counts the workers lost on each item and decides: retry it, or give up and say so."""

    def __init__(self, retries: int = 1):
        self.retries = int(retries)
        self.tries: collections.Counter = collections.Counter()

    def lost(self, key: str, why: str, detail: str = "") -> int | None:
        """Returns None to retry ``key`` on a fresh worker, else the number of workers lost;
        prints ``why`` and what happens next, then ``detail`` (the worker's last words)."""
        self.tries[key] += 1
        retry = self.tries[key] <= self.retries
        if retry:
            what = "; retrying it on a fresh worker"
        else:
            what = (" again" if self.tries[key] > 1 else "") + "; recorded as an error"
        print(f"warning: {why}{what}" + (f"\n{detail}" if detail else ""), file=sys.stderr)
        return None if retry else self.tries[key]


# -- the main-script guard -------------------------------------------------------------------------
def _is_main_guard(node: ast.stmt) -> bool:
    if not isinstance(node, ast.If) or not isinstance(node.test, ast.Compare):
        return False
    parts = [node.test.left, *node.test.comparators]
    names = {p.id for p in parts if isinstance(p, ast.Name)}
    values = {p.value for p in parts if isinstance(p, ast.Constant)}
    return names == {"__name__"} and values == {"__main__"}


def unguarded_main_line() -> int | None:
    """The line of the main script's top-level statement that is running now, when it lies
    outside an ``if __name__ == "__main__":`` block; None when guarded or no script runs."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if main is None or path is None:
        return None
    frame = sys._getframe(1)
    while frame is not None and not (
        frame.f_code.co_name == "<module>" and frame.f_globals is vars(main)
    ):
        frame = frame.f_back
    if frame is None:
        return None
    line = frame.f_lineno
    try:
        tree = ast.parse(Path(path).read_text(), path)
    except (OSError, SyntaxError, ValueError):
        return None
    for node in tree.body:
        if node.lineno <= line <= (node.end_lineno or node.lineno):
            return None if _is_main_guard(node) else line
    return None


def check_main_guard(what: str = "the worker pool") -> None:
    """Raises when ``what`` is started from unguarded top-level code of the main script."""
    line = unguarded_main_line()
    if line is None:
        return
    script = sys.modules["__main__"].__file__
    raise UnguardedMainError(
        f"{script} starts {what} from top-level code (line {line}) outside an "
        f'`if __name__ == "__main__":` block; each worker process re-runs the script to import '
        f"it and would start the run again. Put the call under the guard (agent classes and "
        f"register_agent calls stay at module level), or run in this process (backend 'local', "
        f"--workers 1)"
    )


# -- worker side -----------------------------------------------------------------------------------
def _stderr_to(log: str) -> None:
    """Points fd 2, and sys.stderr on it (a forked child may inherit a replaced one), at ``log``."""
    import faulthandler

    with contextlib.suppress(Exception):
        sys.stderr.flush()
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    os.dup2(fd, 2)
    os.close(fd)
    sys.stderr = open(2, "w", buffering=1, errors="backslashreplace", closefd=False)
    faulthandler.enable(file=sys.stderr)  # a segfault leaves its stack in the log


def _send_error(conn, exc: BaseException, setup: bool) -> None:
    tb = traceback.format_exc()
    try:
        conn.send(("error", tb, exc, setup))
    except Exception:  # an exception that does not pickle
        conn.send(("error", tb, None, setup))


def _worker_main(conn, setup: Callable[[], Any], log: str) -> None:
    """A worker process: builds the handler, then runs what the main process sends until None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's: it stops us
    _stderr_to(log)
    single_thread()
    try:
        handler = setup()
    except Exception as exc:
        _send_error(conn, exc, True)
        return
    try:
        while True:
            try:
                args = conn.recv()
            except EOFError:  # the main process is gone
                return
            if args is None:
                return
            try:
                result = handler.run(*args)
            except Exception as exc:
                _send_error(conn, exc, False)
                continue
            conn.send(("ok", result))
    finally:
        handler.close()


# -- main side -------------------------------------------------------------------------------------
def _tail(log: Path, lines: int = STDERR_TAIL_LINES) -> str:
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.rstrip().splitlines()[-lines:])


def run_pool(
    setup: Callable[[], Any],
    items: Iterable[tuple],
    cfg: PoolConfig = PoolConfig(),
    key: Callable[[tuple], str] = str,
) -> Iterator[Any]:
    """Runs ``handler.run(*item)`` for every item on ``cfg.workers`` worker processes, where
    ``handler = setup()`` once per worker (``setup`` and the items must pickle); yields each
    result as it arrives, or a :class:`Lost` for an item whose workers died on every try.

    The handler raising is an :class:`ItemFailed` here (the run stops, as a local run would).
    Closing the generator early (an exception in the consumer, Ctrl-C) terminates the workers;
    running out of items stops them cleanly.
    """
    from multiprocessing.connection import wait

    queue = collections.deque(items)
    if not queue:
        return
    if cfg.on_lost not in ("record", "raise"):
        raise ValueError(f"on_lost={cfg.on_lost!r} must be 'record' or 'raise'")
    ctx = start_context(cfg.start_method)
    if ctx.get_start_method() != "fork":
        check_main_guard()
    if ctx.get_start_method() == "forkserver" and cfg.preload:
        ctx.set_forkserver_preload(list(cfg.preload))
    logdir = Path(tempfile.mkdtemp(prefix="vtbench-workers-"))
    procs: dict[Any, tuple[Any, Path]] = {}  # connection -> (process, its stderr log)
    busy: dict[Any, tuple] = {}  # connection -> the item it runs
    retries = Retries(cfg.retries)
    dead: list[Any] = []
    numbers = itertools.count(1)
    clean = False

    def spawn():
        parent, child = ctx.Pipe()
        log = logdir / f"worker-{next(numbers)}.log"
        proc = ctx.Process(target=_worker_main, args=(child, setup, str(log)), daemon=True)
        proc.start()
        child.close()
        procs[parent] = (proc, log)
        return parent

    def submit(conn) -> None:
        if queue:
            busy[conn] = queue.popleft()
            try:
                conn.send(busy[conn])
            except OSError:
                dead.append(conn)

    def lose(conn) -> Lost | None:
        """A dead worker: drops it, requeues its item or gives up on it (or raises)."""
        proc, log = procs.pop(conn)
        proc.join(timeout=5)
        item = busy.pop(conn)
        conn.close()
        tail = _tail(log)
        why = (
            f"worker process {proc.pid} died (exit code {proc.exitcode}) while running "
            f"{cfg.noun} {key(item)}"
        )
        said = f"the end of its stderr:\n{tail}" if tail else "it wrote nothing to stderr"
        if cfg.on_lost == "raise":
            raise WorkerDied(f"{why}; {said}")
        attempts = retries.lost(key(item), why, said)
        out = None
        if attempts is None:
            queue.appendleft(item)
        else:
            out = Lost(item, f"{why}; {said}", attempts)
        if queue:
            submit(spawn())
        return out

    try:
        for _ in range(max(1, min(int(cfg.workers), len(queue)))):
            spawn()
        for conn in list(procs):
            submit(conn)
        while busy or dead:
            while dead:
                bad = lose(dead.pop())
                if bad is not None:
                    yield bad
            if not busy:
                break
            sentinel_of = {procs[c][0].sentinel: c for c in busy}
            for ready in wait([*busy, *sentinel_of]):
                conn = sentinel_of.get(ready, ready)
                if conn not in busy:
                    continue
                if ready in sentinel_of:
                    if not conn.poll(0):  # else its last message is still to be read
                        dead.append(conn)
                    continue
                try:
                    msg = conn.recv()
                except (EOFError, OSError):
                    dead.append(conn)
                    continue
                item = busy.pop(conn)
                if msg[0] == "error":
                    _, tb, exc, setup_failed = msg
                    raise ItemFailed(item, f"{cfg.noun} {key(item)}", tb, exc, setup_failed)
                submit(conn)
                yield msg[1]
            # a worker seen dead twice in one round (pipe and sentinel) is handled once
            dead[:] = list(dict.fromkeys(c for c in dead if c in busy))
        clean = True
    finally:
        for conn, (proc, _) in procs.items():
            if clean:
                with contextlib.suppress(OSError):
                    conn.send(None)
            else:
                proc.terminate()
        for conn, (proc, log) in procs.items():
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
                proc.join()
            conn.close()
            with contextlib.suppress(OSError):
                sys.stderr.write(log.read_text(errors="replace"))
        shutil.rmtree(logdir, ignore_errors=True)


@contextlib.contextmanager
def interrupt_on_signals():
    """SIGTERM and SIGINT raise KeyboardInterrupt in the main thread while the block runs (the
    pool's generator is then closed and stops its workers); yields a list that receives the
    number of each signal that arrived. Elsewhere than the main thread it changes nothing."""
    caught: list[int] = []

    def handler(signum, frame):
        caught.append(signum)
        raise KeyboardInterrupt(f"signal {signum}")

    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                old[sig] = signal.signal(sig, handler)
            except (ValueError, OSError):
                pass
    try:
        yield caught
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
