"""What a run writes while it trains: metrics.csv rows and TensorBoard scalars, one callback each.

metrics.csv gets a row per finished training episode (kind "train") and one per evaluation (kind "eval").
A log opened again on the same folder appends, first dropping rows past the agent's step counter, so a run
resumed from an older checkpoint does not count the lost episodes twice.
"""

from __future__ import annotations

import csv
import os
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from experiment.quiet import quiet_tensorflow

if TYPE_CHECKING:
    from agents.base import Agent

COLUMNS = ("kind", "step", "episode", "return", "length", "running_mean", "eval_mean", "eval_std", "seconds")
"""metrics.csv's header. `running_mean` is the mean return of the last `window` training episodes;
`seconds` is training wall-clock time since the run began."""


def agent_metrics(agent: Agent) -> dict[str, float]:
    """The agent's own training signals: `train_metrics()` (losses, entropy) if it has one, and `epsilon`."""
    out: dict[str, float] = {}
    train_metrics = getattr(agent, "train_metrics", None)
    if callable(train_metrics):  # NaN (no update yet) is left out rather than plotted
        out.update({k: float(v) for k, v in train_metrics().items() if np.isfinite(v)})
    epsilon = getattr(agent, "epsilon", None)
    if isinstance(epsilon, (int, float)) and "epsilon" not in out:
        out["epsilon"] = float(epsilon)
    return out


class MetricsLog:
    """metrics.csv of a run folder: a callback writing a row per finished training episode."""

    def __init__(self, folder: Path, agent: Agent, clock: Any, window: int = 100) -> None:
        self.path = folder / "metrics.csv"
        self.clock = clock
        self._recent: deque[float] = deque(agent.episode_returns[-window:], maxlen=window)
        self._file = self._reopen(agent.num_timesteps)
        self._csv = csv.DictWriter(self._file, fieldnames=COLUMNS, extrasaction="ignore")

    def _reopen(self, step: int) -> Any:
        """Keep only whole rows up to `step` (the agent's state) from a session before, then append.

        A row past the loaded step (written after the last checkpoint of a killed run) or torn by a crash
        (its last field missing) is dropped; the kept rows go to a new file that replaces the old one in one
        step, so a kill here loses nothing either.
        """
        kept: list[dict[str, str]] = []
        if self.path.is_file():
            with self.path.open(newline="") as f:
                kept = [row for row in csv.DictReader(f) if _whole(row) and int(row["step"]) <= step]
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(kept)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        return self.path.open("a", newline="")

    @property
    def running_mean(self) -> float:
        return float(np.mean(self._recent)) if self._recent else float("nan")

    def __call__(self, agent: Agent) -> None:
        self._recent.append(agent.episode_returns[-1])
        self._csv.writerow(
            {
                "kind": "train",
                "step": agent.num_timesteps,
                "episode": len(agent.episode_returns),
                "return": agent.episode_returns[-1],
                "length": agent.episode_lengths[-1],
                "running_mean": f"{self.running_mean:.6g}",
                "seconds": f"{self.clock():.3f}",
            }
        )

    def log_eval(self, agent: Agent, mean: float, std: float) -> None:
        self._csv.writerow(
            {
                "kind": "eval",
                "step": agent.num_timesteps,
                "episode": len(agent.episode_returns),
                "eval_mean": f"{mean:.6g}",
                "eval_std": f"{std:.6g}",
                "seconds": f"{self.clock():.3f}",
            }
        )
        self.flush()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def _whole(row: dict[str, str | None]) -> bool:
    """A metrics row that was written completely: its step parses and its last column is there."""
    try:
        int(row.get("step") or "")
    except ValueError:
        return False
    return bool(row.get(COLUMNS[-1]))


class TensorBoardLog:
    """Scalars into TensorBoard event files through `tf.summary`, with no need for the tensorboard package.

    `tf.summary.scalar` lives in tensorboard; the core `tf.summary.write` op with the "scalars" plugin
    metadata writes exactly the same records, which TensorBoard shows as scalar charts. The writes of one
    call run as one traced graph (one per set of tags): eagerly, four scalars an episode cost 3.6 ms, and a
    60,000-step q-learning run on the default maze (2,476 episodes) spent 9 of its 13 s writing them.
    """

    def __init__(self, logdir: Path, agent: Agent, window: int = 100) -> None:
        tf = quiet_tensorflow()
        from tensorflow.core.framework import summary_pb2

        self._tf = tf
        self._metadata = summary_pb2.SummaryMetadata(
            plugin_data=summary_pb2.SummaryMetadata.PluginData(plugin_name="scalars")
        )
        _drop_events_past(tf, logdir, agent.num_timesteps)
        self._writer = tf.summary.create_file_writer(str(logdir))
        self._writes: dict[tuple[str, ...], Any] = {}
        self._recent: deque[float] = deque(agent.episode_returns[-window:], maxlen=window)

    def _traced_write(self, tags: tuple[str, ...]) -> Any:
        """A concrete function writing values[i] under tags[i] at step, called with (int64, float32[n])."""
        tf = self._tf

        def write(step: Any, values: Any) -> None:
            with self._writer.as_default():
                for i, tag in enumerate(tags):
                    tf.summary.write(tag, values[i], step=step, metadata=self._metadata)

        signature = (tf.TensorSpec((), tf.int64), tf.TensorSpec((len(tags),), tf.float32))
        return tf.function(write, autograph=False).get_concrete_function(*signature)

    def scalars(self, step: int, values: dict[str, float]) -> None:
        tags = tuple(values)
        if tags not in self._writes:
            self._writes[tags] = self._traced_write(tags)
        tf = self._tf
        floats = tf.constant([float(v) for v in values.values()], tf.float32)
        self._writes[tags](tf.constant(int(step), tf.int64), floats)

    def __call__(self, agent: Agent) -> None:
        self._recent.append(agent.episode_returns[-1])
        scalars = {
            "episode/return": agent.episode_returns[-1],
            "episode/length": agent.episode_lengths[-1],
            "episode/running_mean": float(np.mean(self._recent)),
        }
        scalars.update({f"train/{k}": v for k, v in agent_metrics(agent).items()})
        self.scalars(agent.num_timesteps, scalars)

    def log_eval(self, agent: Agent, mean: float, std: float) -> None:
        self.scalars(agent.num_timesteps, {"eval/mean_return": mean, "eval/std_return": std})

    def close(self) -> None:
        self._writer.flush()
        self._writer.close()


def _drop_events_past(tf: Any, logdir: Path, step: int) -> None:
    """Resuming from a save at `step`, drop the scalars a killed run wrote after it (as metrics.csv drops
    its rows), so TensorBoard draws one curve, not the lost stretch and its replay on top of each other.

    Event files are TFRecord files of Event protos: each is read whole up to any torn last record (a kill
    mid-write), and rewritten beside itself then renamed over, only if it held such steps.
    """
    from tensorflow.core.util import event_pb2

    if not logdir.is_dir():
        return
    for path in sorted(logdir.glob("events.out.tfevents.*")):
        records = []
        try:
            for record in tf.data.TFRecordDataset(str(path)):
                records.append(record.numpy())
        except tf.errors.DataLossError:
            pass  # a torn last record: the whole ones before it are kept
        kept = [r for r in records if not _past(event_pb2.Event.FromString(r), step)]
        if len(kept) == len(records) and path.stat().st_size == sum(len(r) + 16 for r in records):
            continue  # nothing past `step` and no torn tail (a record costs 16 bytes of framing)
        tmp = logdir / ".rewriting.tmp"  # no "tfevents" in the name: TensorBoard never reads it
        try:
            with tf.io.TFRecordWriter(str(tmp)) as writer:
                for record in kept:
                    writer.write(record)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)


def _past(event: Any, step: int) -> bool:
    return event.HasField("summary") and event.step > step
