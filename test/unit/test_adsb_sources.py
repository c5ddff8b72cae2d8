"""Frame sources: a receiver over TCP (loopback server) that closes the connection is
reconnected, said once; recordings (.jsonl.gz, AVR, Beast dumps); bad input is one line."""
import gzip
import json
import socket
import sys
import threading
import time
from pathlib import Path

import pytest

from shepf_ros.io.adsb.beast import encode
from shepf_ros.io.adsb.files import FileSource, SourceError, paced
from shepf_ros.io.adsb.frames import Frame
from shepf_ros.io.adsb.sources import open_source, parse_address

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsb_synthetic import identification  # noqa: E402

FRAME = identification(0x4840D6, "KLM1023")


class Receiver:
    """A loopback Beast server: each connection gets ``per_connection`` frames, then is closed."""

    def __init__(self, per_connection: int, connections: int):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.thread = threading.Thread(target=self._serve, args=(per_connection, connections), daemon=True)
        self.thread.start()

    def _serve(self, per_connection, connections):
        for c in range(connections):
            conn, _ = self.server.accept()
            with conn:
                for k in range(per_connection):
                    conn.sendall(encode(bytes.fromhex(FRAME), (c * 100 + k) * 1_200_000, 7))
        self.server.close()


def _collect(source, count, timeout=15.0):
    got, deadline = [], time.monotonic() + timeout
    for item in source.frames():
        if item is not None:
            got.append(item)
        if len(got) >= count or time.monotonic() > deadline:
            source.stop.set()
    return got


def test_a_receiver_that_closes_the_connection_is_reconnected_and_said_once():
    rx = Receiver(per_connection=3, connections=2)
    said = []
    source = open_source(f"beast://127.0.0.1:{rx.port}", log=said.append, backoff_max_s=0.5)
    got = _collect(source, 6)
    assert [f.hex for f in got] == [FRAME] * 6 and source.connections == 2 and source.disconnects >= 1
    assert any("closed the connection" in s for s in said) and any("connected to" in s for s in said)
    # stamps: the counter's spacing (0.1 s) within a connection, anchored anew on the next
    assert got[1].stamp - got[0].stamp == pytest.approx(0.1)


def test_a_receiver_that_is_not_there_is_said_once_while_retrying():
    with socket.create_server(("127.0.0.1", 0)) as s:
        port = s.getsockname()[1]  # closed again: nobody listens there
    said = []
    source = open_source(f"127.0.0.1:{port}", log=said.append, backoff_max_s=0.5)
    threading.Timer(1.6, source.stop.set).start()
    assert all(f is None for f in source.frames())
    assert len(said) == 1 and "cannot connect" in said[0] and "retrying" in said[0]


def test_addresses_and_unresolvable_host():
    assert parse_address("localhost:30002") == ("avr", "localhost", 30002)
    assert parse_address("beast://10.0.0.2:30005") == ("beast", "10.0.0.2", 30005)
    assert parse_address("flight.jsonl.gz") is None
    with pytest.raises(SourceError, match="HOST:PORT"):
        parse_address("avr://nowhere")
    source = open_source("no-such-host.invalid:30005", log=print)
    with pytest.raises(SourceError, match="cannot resolve"):
        next(source.frames())


def test_recordings_jsonl_avr_and_beast(tmp_path):
    rows = [{"timestamp": 100.0 + k, "frame": FRAME} for k in range(3)]
    jsonl = tmp_path / "a.jsonl.gz"
    with gzip.open(jsonl, "wt") as f:
        f.write("\n".join(json.dumps(r) for r in rows) + "\nnot json\n")
    src = FileSource(jsonl)
    assert [f.stamp for f in src.frames()] == [100.0, 101.0, 102.0] and src.corrupt == 1
    avr = tmp_path / "a.avr"
    avr.write_text(f"@000000000000{FRAME};\n@000000b71b00{FRAME};\n*{FRAME};\n")
    src = FileSource(avr)
    frames = list(src.frames())
    assert len(frames) == 2 and frames[1].stamp - frames[0].stamp == pytest.approx(1.0) and src.untimed == 1
    beast = tmp_path / "a.bin"
    beast.write_bytes(b"".join(encode(bytes.fromhex(FRAME), k * 6_000_000) for k in range(4)) + b"\x1a\x39zz")
    src = FileSource(beast)
    frames = list(src.frames())
    assert len(frames) == 4 and frames[3].stamp - frames[0].stamp == pytest.approx(1.5) and src.corrupt == 1


def test_bad_files_are_one_line(tmp_path):
    with pytest.raises(SourceError, match="no such file"):
        FileSource(tmp_path / "missing.jsonl")
    with pytest.raises(SourceError, match="unknown recording type"):
        FileSource(tmp_path / "x.csv")
    bad = tmp_path / "bad.jsonl.gz"
    bad.write_bytes(b"this is not gzip")
    with pytest.raises(SourceError, match="cannot read"):
        list(FileSource(bad).frames())


def test_paced_replay_follows_the_stamps():
    slept = []
    frames = [Frame(10.0 + k, FRAME) for k in range(3)]
    clock = iter([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    list(paced(frames, 10.0, sleep=slept.append, monotonic=lambda: next(clock)))
    assert slept == pytest.approx([0.1, 0.2])
    assert list(paced(frames, 0.0, sleep=slept.append)) == frames and len(slept) == 2
