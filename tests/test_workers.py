"""The worker pool evaluation and collection share: results, a lost item's retry and its stderr
tail, a handler that raises, and the main-script guard. Handlers here run no env, so each test
costs only the worker starts."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import textwrap

import pytest

from vtbench.workers import (
    ItemFailed,
    Lost,
    PoolConfig,
    WorkerDied,
    run_pool,
    unguarded_main_line,
)


class Square:
    """Squares numbers; on ``die`` it prints ``words`` to stderr and its process exits with 7;
    on ``segfault`` the process crashes; on ``bad`` it raises."""

    def __init__(self, die: int = -1, words: str = ""):
        self.die, self.words = die, words

    def run(self, x: int):
        if x == self.die:
            sys.stderr.write(self.words + "\n")
            sys.stderr.flush()
            os._exit(7)
        if x == -2:
            import faulthandler

            faulthandler._sigsegv()
        if x == -3:
            raise ValueError(f"no square for {x}")
        return x * x, os.getpid()

    def close(self):
        pass


def _pool(setup, items, **cfg):
    cfg = {"workers": 2, "noun": "number", "preload": (), **cfg}
    return list(run_pool(setup, [(i,) for i in items], PoolConfig(**cfg), key=lambda a: str(a[0])))


def test_every_result_comes_back_once_from_several_workers():
    out = _pool(Square, range(6))
    assert sorted(r[0] for r in out) == [i * i for i in range(6)]
    assert len({pid for _, pid in out}) == 2  # both workers ran items


def test_a_lost_item_is_retried_once_then_lost_with_its_stderr_tail(capfd):
    setup = functools.partial(Square, die=3, words="square: the gel tore at x=3")
    out = _pool(setup, range(5))
    lost = [r for r in out if isinstance(r, Lost)]
    assert sorted(r[0] for r in out if not isinstance(r, Lost)) == [0, 1, 4, 16]
    (item,) = lost
    assert item.item == (3,) and item.attempts == 2
    assert "died (exit code 7) while running number 3" in item.reason
    assert "square: the gel tore at x=3" in item.reason  # the end of the worker's stderr
    err = capfd.readouterr().err
    assert err.count("while running number 3") == 2
    assert "retrying it on a fresh worker" in err and "recorded as an error" in err


def test_a_segfault_is_reported_with_the_python_stack():
    (lost,) = _pool(Square, [-2], workers=1, retries=0)
    assert isinstance(lost, Lost) and lost.attempts == 1
    assert "Segmentation fault" in lost.reason and "in run" in lost.reason


def test_a_lost_item_raises_when_asked():
    setup = functools.partial(Square, die=1)
    with pytest.raises(WorkerDied, match=r"died \(exit code 7\) while running number 1; it wrote"):
        _pool(setup, [1], workers=1, on_lost="raise")


def test_a_raising_handler_stops_the_pool_with_its_traceback():
    with pytest.raises(ItemFailed) as info:
        _pool(Square, [1, -3, 2], workers=1)
    exc = info.value
    assert exc.key == "number -3" and not exc.setup and isinstance(exc.exception, ValueError)
    assert "ValueError: no square for -3" in exc.traceback and "number -3 failed" in str(exc)


def test_a_handler_that_cannot_start_says_so():
    setup = functools.partial(Square, "not a number", 2, 3)  # too many arguments
    with pytest.raises(ItemFailed, match="the worker could not start") as info:
        _pool(setup, [1], workers=1)
    assert info.value.setup and "TypeError" in info.value.traceback


SCRIPT = """
import functools
from vtbench.workers import PoolConfig, run_pool
from tests.test_workers import Square

{call}
"""


@pytest.mark.parametrize("guarded", [False, True])
def test_a_script_starting_the_pool_needs_the_main_guard(tmp_path, guarded):
    call = "out = list(run_pool(Square, [(2,)], PoolConfig(workers=1)))\nprint(out[0][0])"
    if guarded:
        call = "if __name__ == '__main__':\n" + textwrap.indent(call, "    ")
    script = tmp_path / "user_script.py"
    script.write_text(SCRIPT.format(call=call))
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=120
    )
    if guarded:
        assert proc.returncode == 0 and proc.stdout.strip() == "4", proc.stderr[-2000:]
        return
    assert proc.returncode == 1
    assert "UnguardedMainError" in proc.stderr and "user_script.py" in proc.stderr
    assert "(line 6)" in proc.stderr and 'if __name__ == "__main__":' in proc.stderr
    assert "Process" not in proc.stderr  # raised before any worker started


def test_code_outside_a_main_script_is_never_refused():
    assert unguarded_main_line() is None  # pytest's own entry point is guarded
