"""Command-line tools: the ``cbf-filter`` dispatcher, bags (record, replay,
refilter, info), the benchmark, the demo, the soak test and the 2-D example.

Tools may import anything: ``cbf_filter.core``, ``cbf_filter.planner`` and
``cbf_filter.nodes``.
"""
