"""Run a study in a subprocess, for the device-count and multi-process tests of test_run.py.

    python tests/study/engine_worker.py SPEC OUT --tile 2 [--chunk-size N] [--placement spmd]
        [--process I --processes N --port P]      # one process of a jax.distributed run

Prints ``ran <n_legs> <chunk>`` after each chunk it ran, then ``devices <n>`` and
``path <results file>``. Chunk files are kept so the test can inspect them.
"""

import argparse
import sys


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("spec")
    p.add_argument("out")
    p.add_argument("--tile", type=int, required=True)
    p.add_argument("--chunk-size", type=int)
    p.add_argument("--placement", default="device")
    p.add_argument("--process", type=int, default=0)
    p.add_argument("--processes", type=int, default=1)
    p.add_argument("--port", type=int)
    args = p.parse_args()

    import jax

    if args.processes > 1:
        jax.distributed.initialize(
            f"127.0.0.1:{args.port}", num_processes=args.processes, process_id=args.process
        )
    from mjx_legs.study import run as runner

    paths = runner.run_study(
        args.spec,
        args.out,
        chunk_size=args.chunk_size,
        tile=args.tile,
        placement=args.placement,
        progress=False,
        keep_chunks=True,
        on_chunk=lambda n, c: print(f"ran {n} {c}", flush=True),
        wait_timeout=600,
    )
    print("devices", len(jax.local_devices()))
    for path in paths.values():
        print("path", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
