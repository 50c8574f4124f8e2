"""BLAS on one thread, for the studio's small linear algebra.

The calibration's solves and the photo fit multiply matrices of a few hundred
rows: OpenBLAS's second thread saves nothing there, and on a busy 2-core
machine its spinning threads cost more than the work (the photo fit took
85-276 ms with the default threads against 22 ms with one; a 500x252 SVD
4.2 s against 0.03 s while another process kept both cores busy).
"""

from __future__ import annotations

import contextlib


@contextlib.contextmanager
def one_blas_thread():
    """Run the block with BLAS limited to one thread (restored after)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield
