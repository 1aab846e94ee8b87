"""What a receiver pays per message before a role sees it: decode (contracts/codec.py) and admission
(runtime/admission.py), for the messages of a 1024-follower ring in two hosts of 512.

    .venv/bin/python bench/admission.py [--repeat 200]

The messages are built as such a run sends them (columns and matrices): a host's broadcasts of one
sample (131 agents), netem's routing marker to a host with its 262 deliveries, a sensing of 512 states
and a host's provisional actuation of 512 inputs. Each is encoded once, then decoded and admitted
`--repeat` times; prints the payload size and the median of each, in microseconds. In a distributed
run both happen in the receiver's Zenoh callback thread, which holds the GIL while the main loop waits.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from etswarm.contracts import codec  # noqa: E402
from etswarm.contracts.columns import KIND_INDEX, BroadcastColumns, DeliveryColumns  # noqa: E402
from etswarm.contracts.messages import Actuate, Broadcasts, Routed, Sense  # noqa: E402
from etswarm.contracts.rows import Rows  # noqa: E402
from etswarm.runtime.admission import Facts, problem  # noqa: E402

N, HOST = 1024, tuple(range(1, 513))


def messages() -> list[tuple[str, str, object]]:
    rng = np.random.default_rng(1)
    senders = np.array(sorted(rng.choice(HOST, 131, replace=False)), dtype=np.int64)
    trigger = KIND_INDEX["trigger"]
    bc = Broadcasts(10, "h0", BroadcastColumns(10, senders, np.arange(131, dtype=np.int64), np.full(131, trigger, dtype=np.int8),
                                               rng.normal(size=(131, 2))))
    receivers = np.array(sorted(rng.choice(HOST, 262)), dtype=np.int64)
    dc = DeliveryColumns(receivers, receivers + 1, np.arange(262, dtype=np.int64), np.full(262, trigger, dtype=np.int8),
                         np.full(262, 10, dtype=np.int64), np.full(262, 10, dtype=np.int64), rng.normal(size=(262, 2)))
    return [("bcast", "r/msg/h0", bc),
            ("routed", "r/routed/h0", Routed(10, dc.receiver_counts(), (), dc)),
            ("sense", "r/sense/h0", Sense(10, Rows(HOST, rng.normal(size=(512, 2))), Rows((0,), np.zeros((1, 2))))),
            ("actuate", "r/actuate/h0", Actuate(10, "h0", Rows(HOST, rng.normal(size=(512, 2))), {int(i): 1 for i in senders}, False))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200)
    args = parser.parse_args()
    facts = Facts({"h0": frozenset(HOST), "h1": frozenset(range(513, N + 1))}, frozenset(range(1, N + 1)), frozenset(range(0, N + 1)),
                  250, 2, 2, None, frozenset(range(0, N + 1)))
    print("| message | bytes | decode us (median) | admission us (median) |")
    print("|---|---|---|---|")
    for topic, key, message in messages():
        payload = codec.encode(message)  # type: ignore[arg-type]
        decode, admit = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            msg = codec.decode(payload)
            t1 = time.perf_counter()
            why = problem(topic, key, msg, facts)
            t2 = time.perf_counter()
            decode.append(t1 - t0)
            admit.append(t2 - t1)
        if why is not None:
            raise SystemExit(f"{topic}: refused ({why}): the benchmark's message is wrong")
        print(f"| {topic} | {len(payload)} | {statistics.median(decode) * 1e6:.0f} | {statistics.median(admit) * 1e6:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
