"""Glue between Snakemake ``script:`` rules and the package: logging and clean errors."""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from typing import Any

from surfmnet.errors import InputError


def setup_logging(log_path: str | None = None, level: int = logging.INFO) -> None:
    """Log to stderr and, when given, to the rule's log file."""
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_path:
        handlers.append(logging.FileHandler(log_path, mode="w"))
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        handlers=handlers, force=True)


def run_rule(snakemake: Any, func: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """Run ``func(*args, **kwargs)`` for a Snakemake script with logging to ``snakemake.log[0]``.

    A bad input (:class:`InputError`) ends the job with a one-line message naming the
    file and the problem, and exit status 1; any other exception is written to the rule's log
    with its traceback, then re-raised. Snakemake then removes the job's outputs.
    """
    log = snakemake.log[0] if len(snakemake.log) else None
    setup_logging(log)
    logger = logging.getLogger("surfmnet.rule")
    t0 = time.perf_counter()
    try:
        result = func(*args, **kwargs)
    except InputError as err:
        logger.error("bad input: %s", err)
        print(f"surfmnet: error: {err}", file=sys.stderr)
        sys.exit(1)
    except BaseException as err:
        if not isinstance(err, (SystemExit, KeyboardInterrupt)):
            logger.exception("rule %s failed: %s: %s", getattr(snakemake, "rule", "?"), type(err).__name__, err)
        else:
            logger.error("rule %s interrupted (%s)", getattr(snakemake, "rule", "?"), type(err).__name__)
        raise
    logger.info("rule %s finished in %.2fs", getattr(snakemake, "rule", "?"), time.perf_counter() - t0)
    return result
