"""The graph tooling of the whole workspace: bring-up of the node graph (``bringup``:
scenario and parameters, process supervision, monitoring, CLI), the recorder node, the
reports built from bags (``report``, ``replay``), the real-time benchmark (``bench``), the
offline-vs-graph benchmark (``bench_overhead``) with the graph's nodes without science
(``floor``: the middleware's floor) and the graph-vs-offline check (``check``).

Top of the dependency order: may import everything (nodes, experiments, control, the
other packages); nothing but the tests and the thin entry modules imports it.
"""
