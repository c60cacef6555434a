"""Running a test's work from several threads at once."""

import threading


def in_threads(work, count: int) -> list:
    """Call ``work(k)`` for k = 0 .. count - 1, each in its own thread, all at once; the
    exceptions raised (repr), none if every call returned."""
    errors = []

    def run(k):
        try:
            work(k)
        except Exception as exc:          # noqa: BLE001 - the test reports any failure
            errors.append(repr(exc))
    threads = [threading.Thread(target=run, args=(k,)) for k in range(count)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return errors
