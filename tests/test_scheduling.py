"""The coalesced scheduler wake-up (surfmnet.workflow.scheduling)."""

import threading

from surfmnet.workflow.scheduling import coalesce_reevaluation_timers, reevaluate_once


class FakeScheduler:
    """What the wake-up touches of Snakemake's JobScheduler: its open-jobs semaphore."""

    def __init__(self):
        self._open_jobs = threading.Semaphore(0)


def test_one_pending_timer_a_daemon_that_wakes_once():
    s = FakeScheduler()
    first = reevaluate_once(s, 0.2)
    # Snakemake's own method starts a timer per call; here the second call returns the pending one
    assert reevaluate_once(s, 0.2) is first
    assert first.daemon
    assert s._open_jobs.acquire(timeout=10)          # it fires ...
    first.join(timeout=10)
    assert not s._open_jobs.acquire(timeout=0.5)     # ... once: two calls, one release


def test_the_pass_a_timer_wakes_can_start_the_next():
    s = FakeScheduler()
    first = reevaluate_once(s, 0.05)
    assert s._open_jobs.acquire(timeout=10)
    # the pass woken by the release asks again at once, before the timer's thread may have ended
    second = reevaluate_once(s, 0.05)
    assert second is not first
    assert s._open_jobs.acquire(timeout=10)


def test_patch_replaces_the_method_or_changes_nothing():
    class WithMethod:
        def _schedule_reevalutation(self, delay):
            raise AssertionError("the original runs")

    class Without:
        pass

    assert coalesce_reevaluation_timers(WithMethod)
    assert WithMethod._schedule_reevalutation is reevaluate_once
    assert not coalesce_reevaluation_timers(Without)
    assert not hasattr(Without, "_schedule_reevalutation")


def test_installed_snakemake_has_the_method_the_patch_replaces():
    # a renamed method would make the patch a silent no-op
    from snakemake.scheduling.job_scheduler import JobScheduler

    assert callable(getattr(JobScheduler, "_schedule_reevalutation", None))
    original = JobScheduler._schedule_reevalutation
    try:
        assert coalesce_reevaluation_timers()
        assert JobScheduler._schedule_reevalutation is reevaluate_once
    finally:
        JobScheduler._schedule_reevalutation = original
