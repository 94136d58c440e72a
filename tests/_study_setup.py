"""Shared set-up of the study tests: a small 1 x 2 problem and an embedded Dask cluster."""

from __future__ import annotations

import contextlib

from dynamics import paper_model, paper_trajectory

SAMPLES = 80
"""The paper trajectory resampled to this many samples keeps the study tests fast."""


def small_trajectory(samples: int = SAMPLES):
    return paper_trajectory().resample(samples)


def small_model(layout: str = "1x2"):
    return paper_model(layout)


@contextlib.contextmanager
def local_client(n_workers: int = 2):
    """A :class:`distributed.Client` on an embedded cluster of ``n_workers`` processes."""
    import logging

    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()
