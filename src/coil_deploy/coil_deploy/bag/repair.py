"""Repair a bag whose writer was killed: keep every complete chunk, rewrite the metadata.

    python -m coil_deploy.bag repair DIR

A recorder killed with -9 (or the bringup.py that holds it) leaves DIR/<name>.mcap without
its summary, footer and end magic, and no metadata.yaml: neither rosbags nor mcap's
indexed reader opens it. bag/writer.py writes bounded chunks (CHUNK_WALL_S, CHUNK_BYTES),
so all but the last moment is on disk in complete chunks. This reads the file as a stream
(mcap's StreamReader: a chunk is read whole before its records are given, so a truncated
chunk yields nothing), takes the channels and messages of every complete chunk, and
writes them as a new bag (bag/writer.BagWriter: same topics, types and QoS) in place of
the old one; the truncated file is kept beside it as <name>.mcap.truncated (evidence).
A bag that opens already is left as it is.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from coil_deploy.contract.topics import BY_NAME


@dataclass
class RepairReport:
    path: Path
    repaired: bool
    messages: int = 0
    chunks: int = 0
    lost_bytes: int = 0            # the incomplete tail left out
    skipped_topics: tuple[str, ...] = ()
    text: str = ''


def bag_opens(path: Path) -> bool:
    """Whether rosbags opens the bag (metadata.yaml and a complete MCAP file)."""
    from rosbags.rosbag2 import Reader
    try:
        with Reader(path) as reader:
            for _ in reader.messages():
                break
        return True
    except Exception:              # any reason it does not open: it needs repair
        return False


def repair(path: str | Path) -> RepairReport:
    """Recover the complete chunks of the bag directory ``path`` (see the module doc).
    Raises FileNotFoundError / ValueError naming what is wrong."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    from coil_deploy.bag.writer import BagWriter

    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f'{path}: no such bag directory')
    if bag_opens(path):
        return RepairReport(path, False, text=f'{path}: opens as it is: nothing to repair')
    files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        raise ValueError(f'{path}: expected one .mcap file, found '
                         f'{", ".join(f.name for f in files) or "none"}')
    source = files[0]
    size = source.stat().st_size
    channels: dict[int, str] = {}
    messages: list[tuple[str, int, bytes]] = []
    chunks, good_end = 0, 0
    with open(source, 'rb') as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=False)
        records = iter(reader.records)
        last_chunk_pos = None
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except (McapError, EOFError, ValueError, OSError, IndexError) as exc:
                if last_chunk_pos is None and not messages:
                    raise ValueError(f'{source}: not an MCAP file with a complete chunk '
                                     f'({type(exc).__name__}: {exc})') from None
                break
            except Exception as exc:   # a torn record: struct errors and the like
                if not messages and not channels:
                    raise ValueError(f'{source}: unreadable ({type(exc).__name__}: '
                                     f'{exc})') from None
                break
            pos = f.tell()
            if pos != last_chunk_pos:
                last_chunk_pos = pos
                chunks += 1            # records of one chunk share the stream position
                good_end = pos
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                topic = channels.get(record.channel_id)
                if topic is not None:
                    messages.append((topic, record.log_time, bytes(record.data)))
    used = sorted({t for t, _, _ in messages} | set(channels.values()))
    skipped = tuple(t for t in used if t not in BY_NAME)
    topics = [BY_NAME[t] for t in used if t in BY_NAME]
    messages.sort(key=lambda m: m[1])
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        out = Path(tmp) / path.name
        bag = BagWriter(out, topics)
        try:
            for topic, log_ns, data in messages:
                if topic in bag._conns:
                    bag.write(topic, log_ns, data)
        finally:
            bag.close()
        kept = source.with_name(source.name + '.truncated')
        source.rename(kept)
        for item in out.iterdir():
            shutil.move(str(item), str(path / item.name))
    n = sum(1 for t, _, _ in messages if t in BY_NAME)
    return RepairReport(path, True, n, chunks, size - good_end, skipped,
                        f'{path}: recovered {n} messages from the complete chunks of '
                        f'{source.name} ({size - good_end} bytes of an incomplete tail left '
                        f'out); the original is kept as {kept.name}'
                        + (f'; topics not in design.md skipped: {", ".join(skipped)}'
                           if skipped else ''))
