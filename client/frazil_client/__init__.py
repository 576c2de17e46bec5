"""The Frazil client: `Client(url, token).submit(job)` and the `frazil` command line.

    from frazil_client import Client
    c = Client()                                   # FRAZIL_URL / FRAZIL_TOKEN, or the config file
    job = c.submit({"insertion": {"grid": [10, 10, 10]}, "time": {"duration": 0.2}})
    job.wait(progress=True)
    df = job.series()                              # pandas DataFrame, indexed by time (s)
    with job.result() as f:                        # h5py.File of result.h5
        ...
    study = c.study(preset="paper", size="reduced")
    study.wait(progress=True)
"""
from .api import Client, FrazilError, Job, Study
from .config import Settings, load_settings

__all__ = ["Client", "FrazilError", "Job", "Study", "Settings", "load_settings"]
__version__ = "0.1.0"
