"""Event sinks (``mesh.events``): the asyncio sink hands events to the loop's thread; the queue sink never blocks."""

from __future__ import annotations


def test_asyncio_sink_hands_events_to_the_loop_thread() -> None:
    import asyncio
    import threading

    from mesh.events import AsyncioSink, NeighbourAlive, QueueSink

    async def run() -> list[tuple[NeighbourAlive, bool]]:
        loop = asyncio.get_running_loop()
        got: list[tuple[NeighbourAlive, bool]] = []
        done = asyncio.Event()
        loop_thread = threading.get_ident()

        def cb(ev: object) -> None:
            assert isinstance(ev, NeighbourAlive)
            got.append((ev, threading.get_ident() == loop_thread))
            done.set()

        sink = AsyncioSink(loop, cb)
        th = threading.Thread(target=lambda: sink.put(NeighbourAlive(4, True)))  # as a Zenoh thread would
        th.start()
        th.join()
        await asyncio.wait_for(done.wait(), 5)
        return got

    assert asyncio.run(run()) == [(NeighbourAlive(4, True), True)]
    q = QueueSink(maxsize=1)
    assert q.put(NeighbourAlive(1, True)) and not q.put(NeighbourAlive(2, True))  # full: refused, never blocks
    assert q.drain() == [NeighbourAlive(1, True)]
