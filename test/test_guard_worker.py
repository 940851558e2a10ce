"""
The guard's worker process (no rclpy): same rollouts and verdicts as in the trainer's thread.

The rollouts of the closed-loop guard and of ``guard_own_rows`` run in one spawned worker
process with ``guard_async`` (learning/closed_loop_guard.py ``GuardWorker``); these tests check
that it judges bit for bit as the synchronous path on the paper arm, and that a worker that
dies is counted and replaced.  Guard scenarios are short (2 draws, 0.3 s windows).
"""

import json
import os
import signal
import time

from nnftsmc_ros.learning.arm_design import arm_design
from nnftsmc_ros.learning.closed_loop_guard import (choose_job, ClosedLoopConfig,
                                                    ClosedLoopGuard, guard_scenarios,
                                                    GuardWorker, own_rows_job, record_rows,
                                                    WorkerDied)
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_checkpoint
from nnftsmc_ros.learning.online import OnlineConfig, OnlineTrainer
from nnftsmc_ros.learning.training import LAW_GAINS
import numpy as np
import pytest
from test_closed_loop_guard import _rows  # the paper arm's rows of the shipped actors
import torch

pytestmark = pytest.mark.unit

#: s a test waits at most for the worker (spawn, imports, rollouts on a loaded machine).
WAIT_S = 300.0


@pytest.fixture(scope='module')
def shipped():
    """Return the shipped actors of the paper arm."""
    return load_checkpoint(default_checkpoint_path())[0]


@pytest.fixture(scope='module')
def worker():
    """Return one worker process shared by the module's tests (closed at the end)."""
    w = GuardWorker()
    yield w
    w.close()


def _trainer(**changes):
    torch.set_num_threads(1)
    config = OnlineConfig(seed=0, min_buffer=300, warm_updates=40, critic_warmup=20,
                          publish_every=20, guard_draws=2, guard_seed=3, guard_window=0.3,
                          **changes)
    return OnlineTrainer(config, checkpoint_in=default_checkpoint_path())


def _wait(predicate):
    end = time.monotonic() + WAIT_S
    while not predicate():
        assert time.monotonic() < end, 'the guard worker did not answer'
        time.sleep(0.05)


def test_worker_rollouts_equal_the_inline_ones(shipped, worker):
    """Own rows and a closed-loop verdict from the worker process equal the inline ones."""
    cfg = ClosedLoopConfig(draws=2, seed=3, window_s=0.3)
    design = arm_design(2, None, shipped)
    rows = worker.result(worker.submit(own_rows_job, shipped, guard_scenarios(cfg), design,
                                       LAW_GAINS))
    assert rows.shape[0] > 0 and worker.pids() and os.getpid() not in worker.pids()
    assert np.array_equal(rows, record_rows(shipped, guard_scenarios(cfg), design))
    candidate = shipped.with_layers([[(w * 1.05, b) for w, b in joint]
                                     for joint in shipped.layers])
    inline = ClosedLoopGuard(cfg)
    here = inline.choose(candidate, shipped, (0, 1))
    there, guard = worker.result(worker.submit(choose_job, ClosedLoopGuard(cfg), candidate,
                                               shipped, (0, 1)))
    assert there.choice == here.choice and there.tried == here.tried
    assert np.array_equal(there.evaluation.costs, here.evaluation.costs)
    assert np.array_equal(there.published.costs, here.published.costs)
    assert np.array_equal(guard.start.costs, inline.start.costs)  # the caches come back
    assert guard._published[0] == inline._published[0]
    # The worker stays light (a function of this module would import it, and torch, there).
    assert not worker.result(worker.submit(eval, "'torch' in __import__('sys').modules"))


def test_own_rows_in_the_worker_give_the_synchronous_verdicts(shipped):
    """
    guard_async: training waits before the first check until the own rows are in.

    The guard log and the published actors then equal those of the synchronous trainer
    (the paper arm, bc guard with its own rows).
    """
    rows = _rows(shipped, 800, 0)
    logs = []
    for guard_async in (False, True):
        trainer = _trainer(guard='bc', guard_own_rows=True, guard_async=guard_async)
        assert trainer.guard_job == ('own_rows' if guard_async else '')  # from the start
        trainer.add_rows(rows)
        done = 0
        end = time.monotonic() + WAIT_S
        while done < 60:
            ran = trainer.train_steps(60 - done)
            assert ran == 60 - done or trainer.guard_pending
            done += ran
            assert trainer.guard_job in ('own_rows' if guard_async else '', '')
            if guard_async and done < 20:
                assert trainer.updates == 19  # paused before the check after update 20
            assert time.monotonic() < end
            time.sleep(0.0 if ran else 0.05)
        trainer.close()
        assert trainer.own_rows is not None and not trainer.guard_pending
        logs.append((json.dumps(trainer.guard_log), trainer.weights().to_flat()[0]))
        assert len(trainer.guard_log) == 2  # after updates 20 and 40 (then critic warm-up)
        assert np.isfinite(trainer.guard_log[0]['j1']['own_rms'])
    assert logs[0][0] == logs[1][0]
    assert np.array_equal(logs[0][1], logs[1][1])


def test_a_dying_worker_is_counted_and_replaced(shipped):
    """A worker killed under the own-rows job: counted, started again, the rows arrive."""
    trainer = _trainer(guard='bc', guard_own_rows=True, guard_async=True)
    assert trainer.guard_job == 'own_rows'
    pids = trainer.worker.pids()
    assert len(pids) == 1
    os.kill(pids[0], signal.SIGKILL)
    _wait(lambda: trainer._poll_own_rows() and trainer.own_rows is not None)
    assert trainer.worker.deaths == 1 and trainer.worker.jobs == 2
    assert trainer.worker.pids() == []  # closed once its only job is done (bc guard)
    assert trainer.health()[0] == 1 and 'died 1 times' in trainer.health()[1]
    assert trainer.diagnostic_values()['guard_worker_deaths'] == 1
    trainer.close(wait=False)
    assert trainer.worker.pids() == []


def test_a_check_lost_with_its_worker_is_dropped_and_counted(shipped):
    """closed_loop: the worker killed under a check: nothing published, the next check runs."""
    trainer = _trainer(guard='closed_loop', guard_async=True)
    published = []
    trainer.on_publish = published.append
    trainer.add_rows(_rows(shipped, 600, 0))
    assert trainer.train_steps(20) == 20 and trainer.guard_job == 'closed_loop'
    process = trainer.worker.pids()
    os.kill(process[0], signal.SIGKILL)
    _wait(lambda: trainer._guard_poll())
    assert trainer.counters['guard_dropped'] == 1 and trainer.worker.deaths == 1
    assert not published and not trainer.guard_log
    assert trainer.train_steps(20) == 20 and trainer.guard_job == 'closed_loop'
    trainer.close()
    assert len(trainer.guard_log) == 1 and 'closed_loop' in trainer.guard_log[0]


def test_worker_death_between_jobs_and_close():
    """A job that kills the process: WorkerDied, counted; the next job gets a new process."""
    w = GuardWorker()
    with pytest.raises(WorkerDied):
        w.result(w.submit(os._exit, 3))
    assert w.deaths == 1 and w.pids() == []
    assert w.result(w.submit(abs, -4)) == 4
    w.submit(time.sleep, 60.0)
    pids = w.pids()
    manager = w._pool._executor_manager_thread
    w.close()  # does not wait for the job in flight
    assert w.pids() == [] and pids
    # Nor leaves the executor's manager thread behind (at the interpreter's exit it raced
    # concurrent.futures' exit hook over its wake-up pipe: a traceback after a clean stop).
    assert not manager.is_alive()
    with pytest.raises(OSError):
        os.kill(pids[0], 0)  # the process is gone
