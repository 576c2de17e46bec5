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
    longer = job.continue_(0.8)                    # a finished job run on (bit for bit one longer run)
    branch = job.branch({"material": {"friction": 0.1}, "time": {"duration": 0.1}})  # from its bed
    branch.lineage                                 # parent, parent_time, patch
    c.upload_packing("bed.h5")                     # then {"insertion": {"kind": "hdf5", "packing": id}}
    df = c.jobs(where=["material.friction==0.3"], fields=["time.duration"])  # DataFrame, a column per field
    job.tag("fe-sweep"); job.note("the bed of the e sweep"); job.share("bob")  # read-only for bob
    c.submit(doc)                                  # already ran? that job (job.reused), nothing runs
"""
from .api import Client, FrazilError, Job, Study
from .config import Settings, load_settings

__all__ = ["Client", "FrazilError", "Job", "Study", "Settings", "load_settings"]
__version__ = "0.1.0"
