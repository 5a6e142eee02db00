"""One fresh process of the executables-store test (tests/study/test_executables.py).

    python tests/study/store_worker.py CACHE_DIR STORE_DIR

With JAX's persistent cache at CACHE_DIR and the store at STORE_DIR: load a small program from
the store if it is there (and call it), else lower and compile it through
``executables.compile_and_store``. Prints ``source store|compiled``, ``hit 0|1`` (whether
the persistent cache served the compile), ``stored 0|1`` and ``value <x>``.
"""

import os
import sys


def main() -> int:
    cache, store = sys.argv[1:3]
    os.environ["MJX_LEGS_EXECUTABLES"] = store
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    from mjx_legs.study import executables

    def f(x):  # host-side math functions: what a cache-served CPU executable loses
        body = lambda c, _: (jnp.sin(c) @ jnp.cos(c).T + 1.0, None)  # noqa: E731
        return jax.lax.scan(body, x, None, length=5)[0].sum()

    x = jnp.ones((8, 8), jnp.float32)
    name = "small-program"
    devices = jax.local_devices()[:1]
    exe = executables.load(name, devices)
    source = "store"
    hits = []
    if exe is None:
        source = "compiled"
        jax.monitoring.register_event_listener(
            lambda e, **_: hits.append(1) if e == "/jax/compilation_cache/cache_hits" else None
        )
        lowered = jax.jit(f).lower(x)
        hits.clear()
        exe, served = executables.compile_and_store(lowered, name)
        assert served == bool(hits)
    print("source", source)
    print("hit", int(bool(hits)))
    print("stored", int(executables.path(name).exists()))
    print("value", float(exe(x)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
