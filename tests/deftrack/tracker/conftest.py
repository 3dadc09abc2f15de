"""The tracker's compiled kernels load (or, after a change to them, compile) once when these tests are
collected, so that the one-off cost falls outside every test's timeout."""

from __future__ import annotations

from deftrack.tracker import kernels

kernels.warm_up()
