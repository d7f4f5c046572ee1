"""elltio: from a physiotherapist's demonstration to a verified exoskeleton exercise.

The installed distribution is this one namespace. Its stages live in the
repository's root folders and are installed as sub-packages:
``elltio.capture``, ``elltio.fitting``, ``elltio.export`` and ``elltio.pipeline``
(imports go one way: pipeline -> export -> fitting -> capture).
"""

from importlib import metadata

try:
    __version__ = metadata.version("elltio")
except metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "unknown"

from elltio import jitcache as _jitcache

_jitcache.configure()  # before any stage imports numba: compiled kernels never outlive their sources
