"""`tscl router`: a standalone zenoh router for runs spread over several processes or hosts."""

from __future__ import annotations

import logging
import threading

from common.wire.transport import ZenohOptions, open_session

log = logging.getLogger("tscl.router")


def run(opts: ZenohOptions, stop: threading.Event) -> None:
    with open_session(opts):
        log.info("zenoh router listening on %s", ", ".join(opts.listen) or "(config file)")
        stop.wait()
    log.info("router stopped")
