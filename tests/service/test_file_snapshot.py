"""FileSnapshot: a download sends the file as it was when the request opened it, with the
length it announced, whatever happens to the path meanwhile."""
from __future__ import annotations

import os

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from frazil_service.file_snapshot import FileSnapshot


@pytest.fixture
def served(tmp_path):
    """An app whose one route opens the file, then lets the test change it, then sends."""
    path = tmp_path / "f.bin"
    path.write_bytes(bytes(range(256)) * 4096)          # 1 MiB, several chunks
    app = FastAPI()
    hooks = {"between": lambda: None, "length": None}

    @app.get("/f")
    def f():
        snap = FileSnapshot(path, media_type="application/octet-stream", filename="f.bin", length=hooks["length"])
        hooks["between"]()
        return snap

    with TestClient(app) as c:
        yield c, path, hooks


def test_a_file_that_grows_while_sent_comes_at_its_announced_length(served):
    c, path, hooks = served
    original = path.read_bytes()
    hooks["between"] = lambda: open(path, "ab").write(b"more" * 100_000)
    r = c.get("/f")
    assert r.status_code == 200 and r.content == original
    assert int(r.headers["content-length"]) == len(original)


def test_a_file_replaced_by_rename_while_sent_is_the_one_opened(served, tmp_path):
    c, path, hooks = served
    original = path.read_bytes()
    other = tmp_path / "other.bin"

    def replace():
        other.write_bytes(b"x" * 10)
        os.replace(other, path)
    hooks["between"] = replace
    r = c.get("/f")
    assert r.content == original and path.read_bytes() == b"x" * 10


def test_a_given_length_sends_that_prefix(served):
    c, path, hooks = served
    hooks["length"] = 70_000
    r = c.get("/f")
    assert r.content == path.read_bytes()[:70_000] and r.headers["content-length"] == "70000"


@pytest.mark.parametrize("header,start,end", [("bytes=0-99", 0, 100), ("bytes=1000-", 1000, 1 << 20),
                                              ("bytes=-10", (1 << 20) - 10, 1 << 20),
                                              ("bytes=5-9999999", 5, 1 << 20)])
def test_a_single_range(served, header, start, end):
    c, path, _ = served
    r = c.get("/f", headers={"Range": header})
    assert r.status_code == 206 and r.content == path.read_bytes()[start:end]
    assert r.headers["content-range"] == f"bytes {start}-{end - 1}/{1 << 20}"


def test_a_range_past_the_end_is_416_and_several_ranges_get_the_whole_file(served):
    c, path, _ = served
    r = c.get("/f", headers={"Range": f"bytes={1 << 20}-"})
    assert r.status_code == 416 and r.headers["content-range"] == f"bytes */{1 << 20}"
    r = c.get("/f", headers={"Range": "bytes=0-1,5-6"})
    assert r.status_code == 200 and len(r.content) == 1 << 20
