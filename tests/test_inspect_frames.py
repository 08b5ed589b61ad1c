"""``decode_log`` (the streaming decode of weldemu inspect) gives what a plain cantools decode gives.

Reference: every frame of the log read back with python-can and decoded with
cantools' ``Database.decode_message(frame_id, data, decode_choices=False)``,
kept in file order per message; the frames this test corrupts (CRC, length,
unknown id, an error frame) are left out of the reference and counted by the
reason the test gave them. The log holds every DBC message with random
values across each signal's range, in random order, so the columns cross
``CHUNK_FRAMES`` boundaries (also at a chunk of 7 frames).
"""
from __future__ import annotations

import random
from collections import Counter, defaultdict
from pathlib import Path

import can
import pytest
from cantools.database.can import Signal

from canbus.codec import CellCodec, load_database
from weldemu.inspect import frames
from weldemu.inspect.frames import decode_log

FRAMES_PER_MESSAGE = 40
START_S = 1_000_000.25


def _random_value(signal: Signal, rng: random.Random) -> float | int:
    """A value cantools' strict encode accepts: a value-table entry, or a raw value in the DBC range, scaled."""
    if signal.choices:
        return rng.choice(sorted(signal.choices))
    raw_low = round((signal.minimum - signal.offset) / signal.scale)
    raw_high = round((signal.maximum - signal.offset) / signal.scale)
    raw = rng.randint(min(raw_low, raw_high), max(raw_low, raw_high))
    return raw * signal.scale + signal.offset if signal.scale != 1 or signal.offset != 0 else raw


def _write_log(path: Path) -> dict[int, str]:
    """The test log; returns the file positions of the corrupted frames and what each is."""
    codec = CellCodec()
    rng = random.Random(24)
    messages = [m for m in codec.db.messages for _ in range(FRAMES_PER_MESSAGE)]
    rng.shuffle(messages)
    written = [codec.encode(m.name, {s.name: _random_value(s, rng) for s in m.signals if not s.name.endswith("_Crc")})
               for m in messages]
    sp = codec.encode_joint_setpoints([0.1] * 6, [15] * 6, 7)
    corrupted = {
        "crc": can.Message(arbitration_id=sp.arbitration_id, is_extended_id=False, is_fd=True, bitrate_switch=True,
                           data=bytes([sp.data[0] ^ 1]) + bytes(sp.data[1:])),
        "length": can.Message(arbitration_id=codec.frame_id("DriveFeedback1"), is_extended_id=False, data=bytes(7)),
        "unknown id": can.Message(arbitration_id=0x555, is_extended_id=False, data=bytes(8)),
        "error frame": can.Message(is_error_frame=True, arbitration_id=0x20000004, is_extended_id=True, data=bytes(8)),
    }
    where = {}
    for k, (what, msg) in enumerate(corrupted.items()):
        where[37 + 61 * k] = what
        written.insert(37 + 61 * k, msg)
    with can.Logger(str(path)) as log:
        for k, msg in enumerate(written):
            msg.timestamp = START_S + 0.001 * k
            log(msg)
    return where


def _cantools_reference(path: Path, corrupted: dict[int, str]) -> dict[str, dict[str, list]]:
    """Per message: t_s (from the first frame), index and every signal, by cantools' own decode of every
    frame but the corrupted ones."""
    db = load_database()
    reference: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    with can.LogReader(str(path)) as reader:
        read = list(reader)
    for index, msg in enumerate(read):
        if index in corrupted:
            continue
        table = reference[db.get_message_by_frame_id(msg.arbitration_id).name]
        table["t_s"].append(msg.timestamp - read[0].timestamp)
        table["index"].append(index)
        for name, value in db.decode_message(msg.arbitration_id, bytes(msg.data), decode_choices=False).items():
            table[name].append(value)
    return reference


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> tuple[Path, dict[int, str]]:
    path = tmp_path_factory.mktemp("frames") / "every_message.log"
    return path, _write_log(path)


@pytest.mark.parametrize("chunk_frames", [frames.CHUNK_FRAMES, 7])
def test_tables_equal_cantools_decode(log, chunk_frames, monkeypatch):
    path, corrupted = log
    monkeypatch.setattr(frames, "CHUNK_FRAMES", chunk_frames)
    data = decode_log(path, CellCodec())
    reference = _cantools_reference(path, corrupted)
    assert set(data.tables) == set(reference)
    for name, expected in reference.items():
        table = data.tables[name]
        assert list(table) == list(expected), name        # t_s, index, then the DBC's signal order
        for column, values in expected.items():
            assert table[column].tolist() == values, (name, column)    # exact, whatever the dtype
    n_frames = sum(len(t["t_s"]) for t in reference.values()) + len(corrupted)
    assert data.frame_count == n_frames
    assert data.start_s == START_S
    assert data.last_t_s == pytest.approx(0.001 * (n_frames - 1), abs=1e-6)
    assert data.error_frames == 1
    assert dict(data.rejected) == {"crc": 1, "length": 1, "unknown id": 1}
    expected_counts = Counter({name: len(t["t_s"]) for name, t in reference.items()})
    expected_counts.update(["JointSetpoints", "DriveFeedback1", "0x555 (not in DBC)"])
    assert data.counts == expected_counts
