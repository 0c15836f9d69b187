"""Speed benchmarks, one module per ``jspartan bench TARGET`` (:data:`jspartan.cli.BENCHES`).

``sim`` physics, rollouts and rendering; ``mpc`` the batched solver against OSQP;
``model`` streaming latency and backbone throughput; ``metrics`` every metric on a
SPARTAN-sized benchmark; ``loop`` the closed loop and its time split; ``train`` the
training step; ``suite`` (``jspartan bench all``) all of them, resumably, into one JSON
and one markdown table. Every timing goes through :func:`jspartan.bench.timing.timed`.
The library packages (``sims``, ``mpc``, ``jspartan.models``, ``jspartan.metrics``,
``training``) hold no benchmark code.
"""
