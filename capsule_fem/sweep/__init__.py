"""Parameter sweeps on Dask: the sweep file, one run as a task, the results table, and
the driver that runs a sweep resumably.
"""
from capsule_fem._lazy import exports
from capsule_fem._legacy import forwarder

__getattr__, __dir__, __all__ = exports(__name__, {
    'spec': ['Sweep', 'SweepError', 'RunSpec', 'load_sweep', 'parse_sweep'],
    'execute': ['run_sweep'],
}, fallback=forwarder('sweep'))
