"""Memory a job may use on this machine, and the refusal of a job that needs more.

Commands estimate their peak memory from the arrays they will hold (each solver states
its estimate next to its arrays) and call :func:`require_memory` before any work, so a
too-large N or ensemble gives one clear error instead of a MemoryError or the kernel's
out-of-memory killer half-way through."""
from __future__ import annotations

import os
import resource

GIB = 2 ** 30


class TooLarge(ValueError):
    """A job's estimated memory or file size exceeds what this machine has."""


def size_text(nbytes: float) -> str:
    """``nbytes`` as e.g. '59.7 GiB', '312 MiB'."""
    for unit, scale in (("GiB", GIB), ("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if nbytes >= scale:
            return f"{nbytes / scale:.3g} {unit}"
    return f"{int(nbytes)} B"


def available_memory() -> int:
    """Bytes this process can still allocate: MemAvailable of /proc/meminfo (else the
    physical memory), capped by the address-space limit (``ulimit -v``) if one is set."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        avail = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        avail = min(avail, soft)
    return int(avail)


def require_memory(what: str, need: int, advice: str) -> None:
    """TooLarge naming ``what``, the estimate and the limit if ``need`` bytes exceed the
    memory available; ``advice`` says which setting to reduce."""
    have = available_memory()
    if need > have:
        raise TooLarge(f"{what} needs ~{size_text(need)} of memory (estimate), more than "
                       f"the {size_text(have)} available on this machine; {advice}")
