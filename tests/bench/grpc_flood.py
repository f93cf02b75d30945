#!/usr/bin/python3
"""A tenant that floods locd with costly reads, from a process of its own (http_bench section 4).

    grpc_flood.py ADDRESS KEY SITE THREADS SECONDS

THREADS threads, each on its own gRPC channel, call Query.ListPoses(SITE, page_size=1000) in a
loop for SECONDS and print one JSON line: {"ok": n, "refused": n, "seconds": s}. Run it pinned
to another core than the daemon (taskset), so its parsing does not take the daemon's CPU, as a
remote client's would not. Needs Debian's python3-grpcio and the stubs built into
build/clients/python (PYTHONPATH).
"""
import json
import sys
import threading
import time

import grpc
from locd.v1 import query_pb2, query_pb2_grpc


def main():
    address, key, site, threads, seconds = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5])
    counts = {"ok": 0, "refused": 0}
    lock = threading.Lock()
    stop = time.monotonic() + seconds

    def run():
        channel = grpc.insecure_channel(address, options=[("grpc.use_local_subchannel_pool", 1),
                                                          ("grpc.max_receive_message_length", 64 << 20)])
        stub = query_pb2_grpc.QueryStub(channel)
        md = (("authorization", "Bearer " + key),)
        while time.monotonic() < stop:
            try:
                stub.ListPoses(query_pb2.ListPosesRequest(site=site, page_size=1000), metadata=md, timeout=30)
                k = "ok"
            except grpc.RpcError as e:
                k = "refused" if e.code() == grpc.StatusCode.RESOURCE_EXHAUSTED else "error"
            with lock:
                counts[k] = counts.get(k, 0) + 1
        channel.close()

    t0 = time.monotonic()
    ts = [threading.Thread(target=run) for _ in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    counts["seconds"] = time.monotonic() - t0
    print(json.dumps(counts), flush=True)


if __name__ == "__main__":
    main()
