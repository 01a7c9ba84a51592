"""TensorFlow imported without its start-up chatter, before anything else of a deep agent imports it."""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from agents.base import Agent
from agents.registry import agent_class, is_tabular


@contextmanager
def fd2_captured(
    replay: Callable[[BaseException | None], bool] = lambda error: error is not None,
) -> Iterator[None]:
    """The block runs with fd 2 pointed at a temporary file, for the chatter C and C++ libraries print there
    (Python's own logging settings do not reach it); afterwards what it caught is replayed on stderr when
    `replay(the block's exception, or None)` says so. By default: only when the block failed."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 to borrow: nothing to keep quiet either
        yield
        return
    error: BaseException | None = None
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            yield
        except BaseException as e:
            error = e
            raise
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            if replay(error):
                captured.seek(0)
                sys.stderr.write(captured.read().decode(errors="replace"))


def quiet_tensorflow() -> Any:
    """Import TensorFlow with its start-up chatter (oneDNN and absl notices on fd 2) swallowed.

    TF_CPP_MIN_LOG_LEVEL does not reach the notices printed before absl's logging starts, so fd 2 itself
    is pointed at a temporary file during the import; if the import fails, what it printed is replayed.
    """
    if "tensorflow" in sys.modules:
        return sys.modules["tensorflow"]
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    with fd2_captured():
        import tensorflow as tf
    from absl import logging as absl_logging

    absl_logging.set_verbosity(absl_logging.ERROR)
    tf.get_logger().setLevel("ERROR")
    return tf


def quiet_agent_class(name: str) -> type[Agent]:
    """agent_class, with TensorFlow imported quietly first when the agent is a deep one."""
    if not is_tabular(name):
        quiet_tensorflow()
    return agent_class(name)
