"""PyBullet, imported once and quietly: it prints its build time to stderr on first import, and
``import vlmplan`` must print nothing. Every module takes ``pybullet`` from here."""

from ._util import quiet_output

with quiet_output(1, 2):
    import pybullet
import pybullet_data

__all__ = ["pybullet", "pybullet_data"]
