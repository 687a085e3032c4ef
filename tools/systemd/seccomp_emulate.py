#!/usr/bin/env python3
"""Run a command under a seccomp filter that emulates part of tjd.service's sandbox.

Without a running systemd (containers, CI) this is how we check that Python,
numpy, scipy, zstandard and Zenoh still work with the unit's settings:

- ``RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6``: ``socket()`` with any
  other family fails with EAFNOSUPPORT (what systemd's filter returns).
- ``MemoryDenyWriteExecute=yes``: ``mmap`` with PROT_WRITE|PROT_EXEC and
  ``mprotect``/``pkey_mprotect`` with PROT_EXEC fail with EPERM.
- ``SystemCallFilter=~@resources`` + ``SystemCallErrorNumber=EPERM``, for the
  @resources calls the stack makes (``mbind``, OpenBLAS; ``sched_setaffinity``,
  CPU pinning of the setpoint thread): EPERM; except ``sched_setscheduler``,
  which the unit allows back for the setpoint thread's SCHED_FIFO.

Usage: ``python tools/systemd/seccomp_emulate.py COMMAND [ARG...]`` (execs
COMMAND with the filter installed; Linux x86_64 or aarch64 only).
"""

from __future__ import annotations

import ctypes
import errno
import os
import platform
import shutil
import sys

__all__ = ["install_filter", "main", "supported"]

# Per-architecture audit arch and syscall numbers.
_ARCHES = {
    "x86_64": {
        "audit": 0xC000003E,
        "socket": 41,
        "mmap": 9,
        "mprotect": 10,
        "pkey_mprotect": 329,
        "mbind": 237,
        "set_mempolicy": 238,
        "sched_setaffinity": 203,
        "sched_setscheduler": 144,
        "sched_setparam": 142,
        "sched_setattr": 314,
        "setpriority": 141,
        "setrlimit": 160,
    },
    "aarch64": {
        "audit": 0xC00000B7,
        "socket": 198,
        "mmap": 222,
        "mprotect": 226,
        "pkey_mprotect": 288,
        "mbind": 235,
        "set_mempolicy": 237,
        "sched_setaffinity": 122,
        "sched_setscheduler": 119,
        "sched_setparam": 118,
        "sched_setattr": 274,
        "setpriority": 140,
        "setrlimit": 164,
    },
}
# @resources minus sched_setscheduler (SystemCallFilter=sched_setscheduler in the unit).
_RESOURCES = (
    "mbind",
    "set_mempolicy",
    "sched_setaffinity",
    "sched_setparam",
    "sched_setattr",
    "setpriority",
    "setrlimit",
)

AF_UNIX, AF_INET, AF_INET6 = 1, 2, 10
PROT_WRITE, PROT_EXEC = 0x2, 0x4

# classic BPF opcodes
_LD_W_ABS = 0x00 | 0x00 | 0x20
_JEQ_K = 0x05 | 0x10 | 0x00
_JSET_K = 0x05 | 0x40 | 0x00
_RET_K = 0x06 | 0x00
_RET_ALLOW = 0x7FFF0000
_RET_ERRNO = 0x00050000
_RET_KILL_PROCESS = 0x80000000
# struct seccomp_data offsets: nr, arch, instruction_pointer, args[6] (u64, little endian)
_OFF_NR, _OFF_ARCH = 0, 4


def _arg_low(i: int) -> int:
    return 16 + 8 * i


class _SockFilter(ctypes.Structure):
    _fields_ = [
        ("code", ctypes.c_ushort),
        ("jt", ctypes.c_ubyte),
        ("jf", ctypes.c_ubyte),
        ("k", ctypes.c_uint),
    ]


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.POINTER(_SockFilter))]


def supported() -> bool:
    """True on Linux x86_64/aarch64, where :func:`install_filter` works."""
    return sys.platform.startswith("linux") and platform.machine() in _ARCHES


def _program() -> list[tuple[int, int, int, int]]:
    nr = _ARCHES[platform.machine()]
    prog: list[tuple[int, object, object, int]] = []
    labels: dict[str, int] = {}

    def emit(code: int, k: int, jt: object = 0, jf: object = 0) -> None:
        prog.append((code, jt, jf, k))

    def label(name: str) -> None:
        labels[name] = len(prog)

    emit(_LD_W_ABS, _OFF_ARCH)
    emit(_JEQ_K, nr["audit"], 1, 0)
    emit(_RET_K, _RET_KILL_PROCESS)
    emit(_LD_W_ABS, _OFF_NR)
    emit(_JEQ_K, nr["socket"], "socket", 0)
    emit(_JEQ_K, nr["mmap"], "mmap", 0)
    emit(_JEQ_K, nr["mprotect"], "mprotect", 0)
    emit(_JEQ_K, nr["pkey_mprotect"], "mprotect", 0)
    for name in _RESOURCES:
        emit(_JEQ_K, nr[name], "eperm", 0)
    emit(_RET_K, _RET_ALLOW)
    label("socket")
    emit(_LD_W_ABS, _arg_low(0))
    emit(_JEQ_K, AF_UNIX, "allow", 0)
    emit(_JEQ_K, AF_INET, "allow", 0)
    emit(_JEQ_K, AF_INET6, "allow", 0)
    emit(_RET_K, _RET_ERRNO | errno.EAFNOSUPPORT)
    label("mmap")
    emit(_LD_W_ABS, _arg_low(2))
    emit(_JSET_K, PROT_WRITE, 0, "allow")
    emit(_JSET_K, PROT_EXEC, "eperm", "allow")
    label("mprotect")
    emit(_LD_W_ABS, _arg_low(2))
    emit(_JSET_K, PROT_EXEC, "eperm", "allow")
    label("eperm")
    emit(_RET_K, _RET_ERRNO | errno.EPERM)
    label("allow")
    emit(_RET_K, _RET_ALLOW)

    out = []
    for index, (code, jt, jf, k) in enumerate(prog):
        # Jumps are relative to the next instruction.
        rel = [labels[j] - index - 1 if isinstance(j, str) else j for j in (jt, jf)]
        if not all(0 <= r < 256 for r in rel):
            raise RuntimeError(f"BPF jump out of range at {index}: {rel}")
        out.append((code, rel[0], rel[1], k))
    return out


def install_filter() -> None:
    """Install the filter on the calling process (irreversible; inherited by exec and children)."""
    if not supported():
        raise OSError(
            errno.ENOSYS, f"seccomp emulation needs Linux x86_64/aarch64, not {platform.machine()}"
        )
    program = _program()
    filters = (_SockFilter * len(program))(*[_SockFilter(c, jt, jf, k) for c, jt, jf, k in program])
    fprog = _SockFprog(len(program), filters)
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl.argtypes = [
        ctypes.c_int,
        ctypes.c_ulong,
        ctypes.c_void_p,
        ctypes.c_ulong,
        ctypes.c_ulong,
    ]
    pr_set_no_new_privs, pr_set_seccomp, seccomp_mode_filter = 38, 22, 2
    if libc.prctl(pr_set_no_new_privs, 1, None, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_NO_NEW_PRIVS): {os.strerror(err)}")
    if (
        libc.prctl(
            pr_set_seccomp,
            seccomp_mode_filter,
            ctypes.cast(ctypes.pointer(fprog), ctypes.c_void_p),
            0,
            0,
        )
        != 0
    ):
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_SECCOMP): {os.strerror(err)}")


def main(argv: list[str] | None = None) -> int:
    """Install the filter and exec ``argv`` (never returns on success)."""
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print(__doc__, file=sys.stderr)
        return 2
    executable = shutil.which(args[0]) or args[0]
    install_filter()
    os.execv(executable, args)
    return 127  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
