"""One pending re-evaluation timer for Snakemake's local scheduler, instead of one per scheduling pass.

Snakemake (8.x-9.x) starts a new ``threading.Timer`` on every pass of its scheduling loop while a job
rate limit is set (always, from the command line), and each timer's firing runs another pass, so the
timers multiply with every finished job. See ``docs/design/workflow_stages.md``, "The scheduler's timers".
"""

from __future__ import annotations

import threading
from typing import Any

#: the attribute holding the one pending timer on a scheduler
_TIMER = "_surfmnet_reevaluation_timer"


def reevaluate_once(scheduler: Any, delay: float) -> threading.Timer:
    """Wake ``scheduler`` (release its open-jobs semaphore) after ``delay`` seconds, unless a wake-up is
    already pending; the timer is a daemon, so it never holds the process open at exit.

    A firing timer marks itself done before it releases the semaphore, so the pass it wakes can start the
    next one: a wake-up is never lost. Returns the pending timer (a new one, or the one already pending).
    """
    pending = getattr(scheduler, _TIMER, None)
    if pending is not None:
        return pending

    def fire() -> None:
        if getattr(scheduler, _TIMER, None) is timer:
            setattr(scheduler, _TIMER, None)
        scheduler._open_jobs.release()

    timer = threading.Timer(delay, fire)
    timer.daemon = True
    setattr(scheduler, _TIMER, timer)
    timer.start()
    return timer


def coalesce_reevaluation_timers(scheduler_class: Any | None = None) -> bool:
    """Replace Snakemake's ``JobScheduler._schedule_reevalutation`` (sic) by :func:`reevaluate_once`.

    Returns False, changing nothing, when the scheduler has no such method (another Snakemake version).
    """
    if scheduler_class is None:
        try:
            from snakemake.scheduling.job_scheduler import JobScheduler as scheduler_class
        except ImportError:
            return False
    if not callable(getattr(scheduler_class, "_schedule_reevalutation", None)):
        return False
    scheduler_class._schedule_reevalutation = reevaluate_once
    return True
