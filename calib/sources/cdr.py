"""The fast path of ROS 2 bag reading: little-endian CDR messages of one layout decoded by
numpy, a chunk at a time, after the first of each layout was checked against rosbags'
own deserialiser; any other message is deserialised by rosbags (docs/formats.md, ROS 2
bags). The two message types read are WrenchStamped and JointState.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataError
from ..io import shown

WRENCH = "geometry_msgs/msg/WrenchStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"


# A header stamp before 2000-01-01 is not the wall clock: simulation time (use_sim_time),
# which starts at 0 s when the simulator does.
WALL_CLOCK_MIN_NS = 946_684_800 * 1_000_000_000


def is_simulation_time(time_ns: int) -> bool:
    return int(time_ns) < WALL_CLOCK_MIN_NS


def _stamps(sec_ns: np.ndarray, recorded_ns: np.ndarray, topic: str, notes: list[str]
            ) -> tuple[np.ndarray, np.ndarray | None]:
    """Header stamps (ns) in message order and the messages kept (None: all): the
    recording times where a driver leaves every stamp at zero. In simulation time a
    stamp of zero is also a time: the first sample at 0 s, or, when several messages
    precede the first non-zero stamp, messages published before the simulation clock
    started, which are left out (their time is unknown). Zero stamps among non-zero
    wall-clock ones are two publishers on one topic: refused."""
    missing = sec_ns == 0
    if missing.all():
        notes.append(f"{topic}: the header stamps are zero; the recording times are used instead")
        return recorded_ns.copy(), None
    if not missing.any():
        return sec_ns, None
    first = int(np.argmax(~missing))  # the first message with a non-zero stamp
    if is_simulation_time(sec_ns[first]) and not missing[first:].any():
        if first == 1:
            return sec_ns, None  # one sample at simulation time 0
        notes.append(f"{topic}: {first} message(s) stamped 0 s before the simulation clock started were left out")
        return sec_ns[first:], ~missing
    raise DataError(f"topic {topic}: {int(missing.sum())} of {len(missing)} messages have a zero header stamp "
                    "and the others do not: two publishers share the topic; record one driver's topic")


# Messages are decoded a chunk at a time: memory holds one chunk of raw messages.
CHUNK_MESSAGES = 65536


def _align(position: int, size: int) -> int:
    """CDR alignment, counted from the end of the 4-byte encapsulation header."""
    return position + (-(position - 4)) % size


def _cdr_layout(raw: bytes, msgtype: str) -> dict | None:
    """Where the stamp and the float64 values sit in one little-endian CDR message of
    `msgtype` (WrenchStamped: 6 values; JointState: position, velocity, effort arrays),
    its frame_id and joint names; None for anything else (big-endian, trailing bytes):
    such messages are deserialised by rosbags instead."""
    import struct

    if len(raw) < 16 or bytes(raw[0:2]) != b"\x00\x01":
        return None
    def u32(at: int) -> int:
        return struct.unpack_from("<I", raw, at)[0]
    frame_length = u32(12)
    position = 16 + frame_length
    frame_id = bytes(raw[16: 16 + max(frame_length - 1, 0)]).decode("utf-8", "replace")
    if msgtype == WRENCH:
        values = _align(position, 8)
        if values + 48 != len(raw):
            return None
        return {"frame_id": frame_id, "arrays": [(values, 6)], "names": ()}
    position = _align(position, 4)
    if position + 4 > len(raw):
        return None
    count = u32(position)
    position += 4
    names = []
    for _ in range(count):
        position = _align(position, 4)
        if position + 4 > len(raw):
            return None
        length = u32(position)
        names.append(bytes(raw[position + 4: position + 4 + max(length - 1, 0)]).decode("utf-8", "replace"))
        position += 4 + length
    arrays = []
    for _ in range(3):  # position, velocity, effort
        position = _align(position, 4)
        if position + 4 > len(raw):
            return None
        n = u32(position)
        position += 4
        if n:
            position = _align(position, 8)
        arrays.append((position, n))
        position += 8 * n
    if position != len(raw):
        return None
    return {"frame_id": frame_id, "arrays": arrays, "names": tuple(names)}


class Decoder:
    """One topic's messages, collected raw and decoded a chunk at a time.

    Messages of one length share one layout when their bytes agree outside the stamp and
    the float64 values (checked for every message, vectorised): those are decoded by
    numpy from the layout of the first, after that first one was checked against rosbags'
    deserialiser; every other message is deserialised by rosbags."""

    def __init__(self, topic: str, msgtype: str, deserialize, wanted: tuple | None, bag: Path,
                 fields: tuple = ("position", "velocity", "effort")):
        self.topic, self.msgtype, self.deserialize, self.wanted, self.bag = topic, msgtype, deserialize, wanted, bag
        self.label = shown(topic)  # the topic as messages print it (user text: escaped, cut)
        self.keep = (True,) if msgtype == WRENCH else tuple(f in fields for f in ("position", "velocity", "effort"))
        if msgtype == JOINT_STATE and not self.keep[0]:
            raise ValueError("the JointState positions are always read")
        self.raw: list = []
        self.recorded: list[int] = []
        self.parts: list[dict] = []
        self.frames: set[str] = set()
        self.name_sets: dict[tuple, np.ndarray] = {}

    def add(self, recorded: int, raw) -> None:
        self.raw.append(raw)
        self.recorded.append(recorded)
        if len(self.raw) >= CHUNK_MESSAGES:
            self.flush()

    def _index(self, names: tuple) -> np.ndarray | None:
        """Columns of the wanted joints in a message naming `names`; None for a message
        naming none of them (another publisher on the topic, a gripper's driver: skipped)."""
        if names in self.name_sets:
            return self.name_sets[names]
        if self.wanted is not None and not set(names) & set(self.wanted):
            self.name_sets[names] = None
            return None
        if self.wanted is None:
            if self.name_sets:
                raise DataError(f"bag {self.bag}, topic {self.label}: the JointState messages name different "
                                "joints; give the model (--urdf) so that the joints it needs are matched by name")
            self.wanted = names
        known = {name: k for k, name in enumerate(names)}
        missing = [name for name in self.wanted if name not in known]
        if missing:
            listed = ", ".join(missing[:3]) + (f" and {len(missing) - 3} more" if len(missing) > 3 else "")
            named = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
            raise DataError(f"bag {self.bag}, topic {self.label}: a JointState message lacks joint(s) {listed} "
                            f"that the model needs (it names {named or 'no joint'}); the joints are matched by "
                            "name: is this the robot's URDF?")
        index = self.name_sets[names] = np.array([known[name] for name in self.wanted], dtype=int)
        return index

    def flush(self) -> None:
        raws, recorded = self.raw, self.recorded
        self.raw, self.recorded = [], []
        n = len(raws)
        if n == 0:
            return
        part = {"sec": np.zeros(n, dtype=np.int64), "nanosec": np.zeros(n, dtype=np.int64),
                "recorded": np.array(recorded, dtype=np.int64)}
        lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
        done = np.zeros(n, dtype=bool)
        part["skipped"] = np.zeros(n, dtype=bool)
        results = {}
        for length in np.unique(lengths):
            rows = np.flatnonzero(lengths == length)
            fast = self._fast(raws, rows, int(length))
            if fast is not None:
                handled, sec, nanosec, arrays = fast
                done[rows[handled]] = True
                if arrays is None:  # messages of another publisher
                    part["skipped"][rows[handled]] = True
                    continue
                part["sec"][rows[handled]] = sec
                part["nanosec"][rows[handled]] = nanosec
                results[int(length)] = (rows[handled], arrays)
        slow = np.flatnonzero(~done)
        slow_arrays = [self._slow(raws[r], r, part) for r in slow]
        self.parts.append({"part": part, "fast": results, "slow": (slow, slow_arrays), "n": n})

    def _fast(self, raws: list, rows: np.ndarray, length: int):
        first = raws[rows[0]]
        layout = _cdr_layout(first, self.msgtype)
        if layout is None or not self._layout_agrees(first, layout):
            return None
        block = np.frombuffer(b"".join(raws[r] for r in rows), dtype=np.uint8).reshape(len(rows), length)
        structural = np.ones(length, dtype=bool)
        structural[4:12] = False
        for offset, count in layout["arrays"]:
            structural[offset: offset + 8 * count] = False
        same = np.all(block[:, structural] == block[0, structural], axis=1)
        block = block[same]
        sec = np.ascontiguousarray(block[:, 4:8]).view("<i4")[:, 0].astype(np.int64)
        nanosec = np.ascontiguousarray(block[:, 8:12]).view("<u4")[:, 0].astype(np.int64)
        arrays = [np.ascontiguousarray(block[:, offset: offset + 8 * count]).view("<f8") if count
                  else np.zeros((len(block), 0)) for offset, count in layout["arrays"]]
        self.frames.add(layout["frame_id"])
        if self.msgtype == JOINT_STATE:
            index = self._index(layout["names"])
            if index is None:
                return same, sec, nanosec, None
            arrays = [self._pick(a, index, what) if keep else None
                      for a, what, keep in zip(arrays, ("position", "velocity", "effort"), self.keep)]
        return same, sec, nanosec, arrays

    def _pick(self, values: np.ndarray, index: np.ndarray, what: str) -> np.ndarray:
        if values.shape[1] == 0:
            return np.full((len(values), len(index)), np.nan)
        if values.shape[1] <= index.max():
            raise DataError(f"bag {self.bag}, topic {self.label}: a JointState message has fewer {what} values than "
                            "joint names")
        return values[:, index]

    def _layout_agrees(self, raw, layout: dict) -> bool:
        """The layout decodes the message as rosbags does (stamp, values, names)."""
        import struct

        message = self.deserialize(raw, self.msgtype)
        stamp = message.header.stamp
        if struct.unpack_from("<iI", raw, 4) != (stamp.sec, stamp.nanosec):
            return False
        if message.header.frame_id != layout["frame_id"]:
            return False
        if self.msgtype == WRENCH:
            w = message.wrench
            expected = [[w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]]
        else:
            if tuple(message.name) != layout["names"]:
                return False
            expected = [message.position, message.velocity, message.effort]
        for (offset, count), values in zip(layout["arrays"], expected):
            decoded = np.frombuffer(bytes(raw[offset: offset + 8 * count]), dtype="<f8")
            if not np.array_equal(decoded, np.asarray(values, dtype=float), equal_nan=True):
                return False
        return True

    def _slow(self, raw, row: int, part: dict) -> list[np.ndarray]:
        message = self.deserialize(raw, self.msgtype)
        part["sec"][row], part["nanosec"][row] = message.header.stamp.sec, message.header.stamp.nanosec
        if len(self.frames) < 8:
            self.frames.add(message.header.frame_id)
        if self.msgtype == WRENCH:
            w = message.wrench
            return [np.array([[w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]])]
        index = self._index(tuple(message.name))
        if index is None:
            part["skipped"][row] = True
            return None
        return [self._pick(np.asarray(values, dtype=float)[None, :], index, what)
                for values, what in zip((message.position, message.velocity, message.effort),
                                        ("position", "velocity", "effort"))]

    def _gather(self) -> tuple[list, list, list, list, int]:
        """Every chunk's stamps, recording times and values in message order, without the
        messages of another publisher; and how many those were."""
        n_arrays = 1 if self.msgtype == WRENCH else 3
        width = 6 if self.msgtype == WRENCH else len(self.wanted)
        sec, nanosec, recorded, arrays = [], [], [], [[] for _ in range(n_arrays)]
        skipped = 0
        for chunk in self.parts:
            part, n = chunk["part"], chunk["n"]
            filled = [np.full((n, width), np.nan) if self.keep[k] else None for k in range(n_arrays)]
            for rows, values in chunk["fast"].values():
                for k in range(n_arrays):
                    if self.keep[k]:
                        filled[k][rows] = values[k]
            for row, values in zip(*chunk["slow"]):
                if values is None:
                    continue
                for k in range(n_arrays):
                    if self.keep[k]:
                        filled[k][row] = values[k][0]
            kept = ~part["skipped"]
            skipped += int((~kept).sum())
            sec.append(part["sec"][kept])
            nanosec.append(part["nanosec"][kept])
            recorded.append(part["recorded"][kept])
            for k in range(n_arrays):
                arrays[k].append(None if filled[k] is None else filled[k][kept])
            chunk.clear()  # the decoded chunk is in `arrays` now
        return sec, nanosec, recorded, arrays, skipped

    def result(self, notes: list[str]) -> dict:
        """The topic's stamps (ns) and values in stamp order; notes on what was done."""
        if not self.parts:
            raise DataError(f"bag {self.bag}: topic {self.label} has no message")
        sec, nanosec, recorded, arrays, skipped = self._gather()
        if skipped:
            notes.append(f"{self.label}: {skipped} JointState message(s) name none of the model's joints (another "
                         "publisher on the topic): left out")
        if skipped and not any(len(r) for r in recorded):
            raise DataError(f"bag {self.bag}, topic {self.label}: no JointState message names the model's joints "
                            f"({', '.join(self.wanted[:4])}, ...); is this the robot's URDF?")
        sec_ns = np.concatenate(sec) * 1_000_000_000 + np.concatenate(nanosec)
        time_ns, kept = _stamps(sec_ns, np.concatenate(recorded), self.label, notes)
        values = [np.vstack(a) if self.keep[k] else None for k, a in enumerate(arrays)]
        if kept is not None:
            values = [None if v is None else v[kept] for v in values]
        order = _sorted_by_stamp(time_ns, self.label, notes)
        if order is not None:
            time_ns, values = time_ns[order], [None if v is None else v[order] for v in values]
        if len(self.frames) > 1:
            notes.append(f"{self.label}: several frame_ids ({', '.join(shown(f) for f in sorted(self.frames))})")
        if self.msgtype == WRENCH:
            if not np.all(np.isfinite(values[0])):
                bad = int(np.flatnonzero(~np.all(np.isfinite(values[0]), axis=1))[0])
                raise DataError(f"bag {self.bag}, topic {self.label}: message {bad + 1} (in stamp order) has a "
                                "non-finite wrench")
            return {"topic": self.topic, "frame_id": sorted(self.frames)[0] if self.frames else "",
                    "time_ns": time_ns, "values": values[0]}
        position, velocity, effort = values
        if not np.all(np.isfinite(position)):
            row, col = (int(v[0]) for v in np.nonzero(~np.isfinite(position)))
            raise DataError(f"bag {self.bag}, topic {self.label}: message {row + 1} (in stamp order) has no finite "
                            f"position for joint {self.wanted[col]}")
        return {"topic": self.topic, "names": tuple(self.wanted), "time_ns": time_ns, "position": position,
                "velocity": velocity, "effort": effort}


def _sorted_by_stamp(time_ns: np.ndarray, topic: str, notes: list[str]) -> np.ndarray | None:
    if len(time_ns) > 1 and np.any(np.diff(time_ns) < 0):
        notes.append(f"{topic}: {int((np.diff(time_ns) < 0).sum())} message(s) recorded out of stamp order were "
                     "put in stamp order")
        return np.argsort(time_ns, kind="stable")
    return None


