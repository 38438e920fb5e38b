"""The hang behind ppo_run.sharding_for's refusal (docs/benchmarks.md, "Several GPUs of one host"), without
the project: a batched Cholesky of [n, 42, 42] sharded over 2 forced CPU devices, in a loop.

  timeout 60 python docs/benchmarks/cpu_lapack_hang.py 64 2000   # hung in 5 of 6 tries (2 cores, jax/jaxlib 0.10.2)
  timeout 60 python docs/benchmarks/cpu_lapack_hang.py 32 3000   # ran (3 of 3 at 20000 steps too, as did n = 2 to 24)

On a 2-core machine both of XLA's CPU pool threads end up in lapack_spotrf's ParallelBatchMap, each
waiting for the parts of its batch that it queued on that same pool. A third argument sets the number
of forced devices (default 2; it hung only with as many as cores), e.g. on 16 cores:

  timeout 60 python docs/benchmarks/cpu_lapack_hang.py 1024 2000 16
"""

import os
import sys

devices = int(sys.argv[3]) if len(sys.argv) > 3 else 2
os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
os.environ["JAX_PLATFORMS"] = "cpu"
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax.sharding import NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

n, iters = int(sys.argv[1]), int(sys.argv[2])
sharding = NamedSharding(jax.make_mesh((devices,), ("d",)), P("d"))
a = jax.random.normal(jax.random.PRNGKey(0), (n, 42, 42))
a = jax.device_put(a @ jnp.swapaxes(a, -1, -2) + 42 * jnp.eye(42), sharding)
loop = jax.jit(lambda a: jax.lax.fori_loop(0, iters, lambda i, x: x + 1e-3 * jnp.linalg.cholesky(x), a),
               in_shardings=sharding, out_shardings=sharding)
print(n, devices, jax.__version__, float(loop(a).sum()), flush=True)
