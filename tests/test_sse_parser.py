"""The one SSE parser (lightnet.client's, which the API tests' ``sse`` helper uses too) against an
event stream written by hand: comments, a retry field, multi-line data, ids that carry over, a
field without the space after its colon, and the bytes cut into chunks anywhere, mid-line
included. The expected events are written out here, not produced by the code under test."""

from __future__ import annotations

import httpx
import pytest

from lightnet.client import ApiClient

from helpers.coordinator import sse

STREAM = (
    ": connected, a comment the parser ignores\n"
    "retry: 3000\n"
    "\n"                                    # a block of no data: no event
    "id: 1\n"
    "event: state\n"
    'data: {"state": "queued"}\n'
    "\n"
    "id: 2\n"
    "event: tile\n"
    'data: {"index": 0,\n'
    'data:  "done": 1}\n'                  # the lines of data joined with "\n"
    "\n"
    ":keep-alive\n"
    "\n"
    "event: phase\n"                       # no id: the last one (2) still holds
    'data: {"phase": "setup"}\n'
    "\n"
    'data:{"no": "space"}\n'              # no event: "message"; no space after the colon
    "id: 3\n"
    "\n"
    "event: state\n"
    "id: 4\n"
    'data: {"state": "done"}\n'
    "\n"
).encode()

EXPECTED = [
    ("1", "state", {"state": "queued"}),
    ("2", "tile", {"index": 0, "done": 1}),
    ("2", "phase", {"phase": "setup"}),
    ("3", "message", {"no": "space"}),
    ("4", "state", {"state": "done"}),
]


def chunked(size: int) -> list[bytes]:
    return [STREAM[i:i + size] for i in range(0, len(STREAM), size)]


def mock_client(chunks: list[bytes], seen: list[str]) -> httpx.Client:
    """An httpx client whose every events request streams ``chunks``, one read each."""
    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.url.path)
        return httpx.Response(200, headers={"content-type": "text/event-stream"}, content=iter(chunks))
    return httpx.Client(base_url="http://lightnet.test", transport=httpx.MockTransport(handler))


@pytest.mark.parametrize("size", [1, 7, 64, len(STREAM)], ids=lambda n: f"chunks-of-{n}")
def test_the_api_tests_sse_helper_reads_the_hand_written_stream(size):
    chunks = chunked(size)
    assert size == len(STREAM) or any(not c.endswith(b"\n") for c in chunks), "some chunk ends mid-line"
    seen: list[str] = []
    with mock_client(chunks, seen) as http:
        assert sse(http, "j1") == EXPECTED
    assert seen == ["/v1/jobs/j1/events"]


@pytest.mark.parametrize("size", [1, 7], ids=lambda n: f"chunks-of-{n}")
def test_the_clients_events_read_the_same_and_stop_at_the_terminal_state(size):
    seen: list[str] = []
    client = ApiClient("http://lightnet.test")
    client.http.close()
    client.http = mock_client(chunked(size), seen)
    try:
        assert list(client.events("j1")) == EXPECTED
    finally:
        client.close()
    assert seen == ["/v1/jobs/j1/events"]   # "done" ended it: no reconnect, no GET of the job


def test_a_stop_condition_ends_the_helpers_read_early():
    with mock_client(chunked(5), []) as http:
        assert sse(http, "j1", stop=lambda ev: ev[1] == "tile") == EXPECTED[:2]
