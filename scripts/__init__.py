"""Developer scripts of past investigations, run from the repository root as ``python -m scripts.NAME``.

What a user needs is a ``uavplan`` command (``uavplan bench large``, ``uavplan bench service``,
``uavplan bench throughput``, ...); these scripts reproduce figures quoted in docs/bench/.
"""
