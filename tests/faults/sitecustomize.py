"""Fault injection for tests/test_faults.py: kill this process at a chosen atomic write.

Put this folder on PYTHONPATH and set ``EPS_FAULT=<file name>:<n>:<before|after>``: the n-th
``os.replace`` onto a file of that name (the last step of every atomic write) kills the process
with SIGKILL just before the rename (the temporary is written, the old file untouched) or just
after it (the file is in place, the outputs after it are not). Every child process inherits it.
"""

import os
import signal

_SPEC = os.environ.get("EPS_FAULT")
if _SPEC:
    _NAME, _NTH, _WHEN = _SPEC.split(":")
    _SEEN = [0]
    _REAL_REPLACE = os.replace

    def _replace(src, dst, *args, **kwargs):
        if os.path.basename(os.fspath(dst)) != _NAME:
            return _REAL_REPLACE(src, dst, *args, **kwargs)
        _SEEN[0] += 1
        if _SEEN[0] == int(_NTH) and _WHEN == "before":
            os.kill(os.getpid(), signal.SIGKILL)
        _REAL_REPLACE(src, dst, *args, **kwargs)
        if _SEEN[0] == int(_NTH) and _WHEN == "after":
            os.kill(os.getpid(), signal.SIGKILL)
        return None

    os.replace = _replace
