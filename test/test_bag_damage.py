"""Damaged bags: truncation at many offsets, random byte flips, broken metadata, and recovery.

The contract for every reader call: a result or a BagError naming the file,
within a bound of CPU time (TIME_BOUND_S each; these bags read in
milliseconds, so the bound only catches runaway work and allocations; CPU
time, not wall time, which a loaded machine stretches).  Salvage and
recovery keep exactly the messages of the chunks that are complete before
a cut, and never return a message that differs from what was written.
"""

from __future__ import annotations

import random
import shutil
import time
import warnings
from pathlib import Path
from typing import List, Tuple

import pytest
from bag_support import sample_stream, write_bag
from mcap.reader import make_reader

from gyro_sim.errors import BagError
from gyro_sim.recording import BagReader, recover

N = 200
TIME_BOUND_S = 2.0


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A bag of many small chunks and, per chunk, its end offset and message count."""
    path = tmp_path_factory.mktemp("ref") / "ref"
    records = sample_stream(N)
    write_bag(path, records, chunk_bytes=1500)
    with open(path / "ref_0.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    with BagReader(path) as r:
        f = r._files[0]
        per_chunk = [len(r._chunk(f, c.chunk_start_offset)[1]) for c in chunks]
    ends = [(c.chunk_start_offset + c.chunk_length, n) for c, n in zip(chunks, per_chunk)]
    assert len(ends) > 20, "the reference bag should have many chunks"
    return path, records, ends


def _expected_after_cut(ends: List[Tuple[int, int]], cut: int) -> int:
    return sum(n for end, n in ends if end <= cut)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _timed(fn):
    t0 = time.process_time()
    try:
        return fn()
    finally:
        assert time.process_time() - t0 < TIME_BOUND_S, "reader took too long"


def _read(path: Path, salvage: bool):
    with BagReader(path, salvage=salvage) as r:
        return [(m.topic, m.data, m.log_time_ns, m.publish_time_ns) for m in r.messages()]


def _cuts(size: int) -> List[int]:
    rng = random.Random(20240611)
    return sorted({1, 7, 8, 9, 20, size - 1, size - 8, size - 30, size - 40, *rng.sample(range(10, size - 1), 45)})


def test_truncation_strict_refuses_and_salvage_keeps_complete_chunks(reference, tmp_path):
    path, records, ends = reference
    data = (path / "ref_0.mcap").read_bytes()
    for cut in _cuts(len(data)):
        bag = tmp_path / f"cut{cut}"
        _copy(path, bag)
        (bag / "ref_0.mcap").write_bytes(data[:cut])
        with pytest.raises(BagError, match=r"ref_0\.mcap: (truncated|not an MCAP file)"):
            _timed(lambda: _read(bag, salvage=False))
        header_end = 8 + 9 + int.from_bytes(data[9:17], "little")
        if cut < header_end:
            with pytest.raises(BagError, match=r"ref_0\.mcap: truncated"):
                _timed(lambda: _read(bag, salvage=True))
            continue
        got = _timed(lambda: _read(bag, salvage=True))
        # The summary is gone with the cut, so only complete chunks count.
        want = _expected_after_cut(ends, cut) if cut < ends[-1][0] else 2 * N + 1
        assert got == records[: len(got)], f"salvage at cut {cut} returned altered messages"
        assert len(got) == want, f"cut at {cut}: salvage kept {len(got)}, complete chunks hold {want}"


def test_random_byte_flips_give_a_result_or_bag_error(reference, tmp_path):
    path, records, _ = reference
    data = (path / "ref_0.mcap").read_bytes()
    rng = random.Random(7)
    outcomes = {"strict_ok": 0, "strict_error": 0, "salvage_ok": 0, "salvage_error": 0}
    for k in range(60):
        pos = rng.randrange(len(data))
        damaged = bytearray(data)
        damaged[pos] ^= 1 << rng.randrange(8)
        bag = tmp_path / f"flip{k}"
        _copy(path, bag)
        (bag / "ref_0.mcap").write_bytes(bytes(damaged))
        try:
            got = _timed(lambda: _read(bag, salvage=False))
            # CRCs cover the whole data section and the summary: a silent change is a bug.
            assert got == records, f"strict read of a flip at {pos} returned altered messages"
            outcomes["strict_ok"] += 1
        except BagError as exc:
            assert "ref" in str(exc), exc
            outcomes["strict_error"] += 1
        try:
            got = _timed(lambda: _read(bag, salvage=True))
            it = iter(records)
            assert all(any(g == r for r in it) for g in got), f"salvage after a flip at {pos} altered a message"
            outcomes["salvage_ok"] += 1
        except BagError as exc:
            assert "ref" in str(exc), exc
            outcomes["salvage_error"] += 1
    # With CRCs on, nearly every flip is detected by the strict reader.
    assert outcomes["strict_error"] >= 55, outcomes
    assert outcomes["salvage_ok"] >= 50, outcomes


@pytest.mark.parametrize(
    "text, message",
    [
        ("", r"metadata\.yaml: no rosbag2_bagfile_information map"),
        ("rosbag2_bagfile_information: [1\n", r"metadata\.yaml: not valid YAML"),
        ("rosbag2_bagfile_information:\n  version: 10\n", r"version 10 is not supported"),
        ("rosbag2_bagfile_information:\n  version: 9\n", r"invalid bag metadata: missing key"),
    ],
)
def test_broken_metadata_is_refused(reference, tmp_path, text, message):
    path, _, _ = reference
    bag = _copy(path, tmp_path / "meta")
    (bag / "metadata.yaml").write_text(text)
    with pytest.raises(BagError, match=message):
        _timed(lambda: _read(bag, salvage=False))
    # Salvage reads the storage file anyway and says what was wrong.
    with BagReader(bag, salvage=True) as r:
        assert r.message_count == 2 * N + 1 and r.problems


def test_metadata_disagreeing_with_the_file_is_refused(reference, tmp_path):
    path, _, _ = reference
    bag = _copy(path, tmp_path / "counts")
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace(f"message_count: {N}\n", f"message_count: {N + 1}\n", 1)
                    .replace(f"message_count: {2 * N + 1}\n", f"message_count: {2 * N + 2}\n"))
    with pytest.raises(BagError, match=rf"says {N + 1} messages on /clock, the storage file has {N}"):
        _read(bag, salvage=False)


def test_missing_and_empty_files_are_refused(reference, tmp_path):
    path, _, _ = reference
    with pytest.raises(BagError, match=r"nowhere: no such bag"):
        BagReader(tmp_path / "nowhere")
    bag = _copy(path, tmp_path / "nomcap")
    (bag / "ref_0.mcap").unlink()
    with pytest.raises(BagError, match=r"storage file .*ref_0\.mcap is missing"):
        BagReader(bag)
    bag = _copy(path, tmp_path / "nometa")
    (bag / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=r"metadata\.yaml: missing \(not a finished bag; gyro_record --recover"):
        BagReader(bag)
    bag = _copy(path, tmp_path / "empty")
    (bag / "ref_0.mcap").write_bytes(b"")
    with pytest.raises(BagError, match=r"ref_0\.mcap: the file is empty"):
        BagReader(bag)
    (bag / "ref_0.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match=r"ref_0\.mcap: not an MCAP file \(bad magic"):
        BagReader(bag)


def test_recover_after_cut_keeps_every_complete_chunk(reference, tmp_path):
    """As after SIGKILL: no summary, no metadata.yaml, a partial chunk at the end."""
    path, records, ends = reference
    data = (path / "ref_0.mcap").read_bytes()
    rng = random.Random(3)
    for cut in sorted(rng.sample(range(200, ends[-1][0]), 12)):
        bag = tmp_path / f"killed{cut}"
        bag.mkdir()
        (bag / f"killed{cut}_0.mcap").write_bytes(data[:cut])
        report = _timed(lambda: recover(bag))
        want = _expected_after_cut(ends, cut)
        assert report.recovered and report.message_count == want
        assert _read(bag, salvage=False) == records[:want]  # strict, CRCs on
        from rosbags.highlevel import AnyReader

        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with AnyReader([bag]) as reader:
                assert sum(c.msgcount for c in reader.connections) == want
                assert sum(1 for _ in reader.messages()) == want
        # Recovering again finds nothing to do.
        assert not recover(bag).recovered


def test_recover_refusals_and_intact_bag(reference, tmp_path):
    path, _, _ = reference
    with pytest.raises(BagError, match="not a bag directory"):
        recover(tmp_path / "nothing")
    (tmp_path / "emptydir").mkdir()
    with pytest.raises(BagError, match=r"no storage file emptydir_0\.mcap to recover"):
        recover(tmp_path / "emptydir")
    bag = _copy(path, tmp_path / "intact")
    before = (bag / "ref_0.mcap").read_bytes()
    report = recover(bag)
    assert not report.recovered and report.message_count == 2 * N + 1
    assert (bag / "ref_0.mcap").read_bytes() == before
