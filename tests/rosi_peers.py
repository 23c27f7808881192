"""Build and run the test peers on ROS-Industrial's own simple_message library (tests/rosi/peer.cpp on the vendored
tests/third_party/simple_message, industrial_core, BSD licence in tests/third_party/simple_message/LICENSE).

`build(swap)` compiles the library's sources and the peer with the system g++ (`-std=c++11 -include cstdio
-DSIMPLE_MESSAGE_LINUX -DSTDIOLOG`, plus `-DBYTE_SWAPPING` for big-endian frames as industrial_core's
simple_message_bswap target is built) into a folder under .cache/rosi keyed by a hash of the sources and flags,
so a second run reuses it. `compiler()` is None where no C++ compiler exists (the tests then skip, saying so;
.ci/run installs g++).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor

HERE = os.path.dirname(os.path.abspath(__file__))
LIB = os.path.join(HERE, "third_party", "simple_message")
PEER_SRC = os.path.join(HERE, "rosi", "peer.cpp")
CACHE = os.path.join(os.path.dirname(HERE), ".cache", "rosi")
# the library's sources the peers use (simple_message/CMakeLists.txt SRC_FILES, without UDP and the message
# types the peers do not send)
SOURCES = ("byte_array", "simple_message", "smpl_msg_connection", "socket/simple_socket", "socket/tcp_socket",
           "socket/tcp_client", "socket/tcp_server", "joint_data", "joint_traj_pt", "messages/joint_traj_pt_message",
           "messages/joint_message", "robot_status", "messages/robot_status_message")
FLAGS = ("-std=c++11", "-O0", "-include", "cstdio", "-DSIMPLE_MESSAGE_LINUX", "-DSTDIOLOG")
_lock = threading.Lock()


def compiler() -> str | None:
    return shutil.which(os.environ.get("CXX", "g++")) or shutil.which("c++")


def _key(swap: bool) -> str:
    h = hashlib.sha256(repr((FLAGS, swap, compiler())).encode())
    for src in [os.path.join(LIB, "src", s + ".cpp") for s in SOURCES] + [PEER_SRC]:
        h.update(open(src, "rb").read())
    for root, _, files in sorted(os.walk(os.path.join(LIB, "include"))):
        for f in sorted(files):
            h.update(open(os.path.join(root, f), "rb").read())
    return h.hexdigest()[:16]


def build(swap: bool = False) -> str:
    """Path of the rosi_peer executable (built on first use; cached). Raises RuntimeError with the compiler's
    output when the build fails."""
    cxx = compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler (g++) on PATH")
    flags = list(FLAGS) + (["-DBYTE_SWAPPING"] if swap else [])
    out_dir = os.path.join(CACHE, ("bswap-" if swap else "") + _key(swap))
    exe = os.path.join(out_dir, "rosi_peer")
    with _lock:
        if os.path.exists(exe):
            return exe
        tmp = f"{out_dir}.tmp{os.getpid()}"
        os.makedirs(tmp, exist_ok=True)
        inc = ["-I", os.path.join(LIB, "include")]

        def cc(src):
            obj = os.path.join(tmp, os.path.basename(src) + ".o")
            r = subprocess.run([cxx, *flags, *inc, "-c", src, "-o", obj], capture_output=True, text=True)
            if r.returncode:
                raise RuntimeError(f"g++ failed on {src}:\n{r.stderr[-4000:]}")
            return obj

        srcs = [os.path.join(LIB, "src", s + ".cpp") for s in SOURCES] + [PEER_SRC]
        with ThreadPoolExecutor(max_workers=2) as pool:
            objs = list(pool.map(cc, srcs))
        r = subprocess.run([cxx, *objs, "-o", os.path.join(tmp, "rosi_peer"), "-pthread"], capture_output=True,
                           text=True)
        if r.returncode:
            raise RuntimeError(f"linking rosi_peer failed:\n{r.stderr[-4000:]}")
        if os.path.exists(out_dir):                   # another process finished first
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            os.replace(tmp, out_dir)
        return exe


class Peer:
    """A running rosi_peer: its stderr report lines collected by a thread (`lines`), stdout (the library's
    log) kept in `log`."""

    def __init__(self, exe: str, *args, cwd: str | None = None):
        self.proc = subprocess.Popen([exe, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, cwd=cwd)
        self.lines, self.log = [], []
        self._threads = [threading.Thread(target=self._read, args=(self.proc.stderr, self.lines), daemon=True),
                         threading.Thread(target=self._read, args=(self.proc.stdout, self.log), daemon=True)]
        for t in self._threads:
            t.start()

    @staticmethod
    def _read(stream, out):
        for line in stream:
            out.append(line.rstrip("\n"))

    def wait_line(self, prefix: str, timeout: float = 20.0) -> str | None:
        """The first report line starting with prefix (waiting up to timeout s), or None."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for ln in list(self.lines):
                if ln.startswith(prefix):
                    return ln
            if self.proc.poll() is not None and not any(t.is_alive() for t in self._threads[:1]):
                break
            time.sleep(0.01)
        return next((ln for ln in self.lines if ln.startswith(prefix)), None)

    def finish(self, timeout: float = 60.0) -> int:
        """Wait for the peer to exit (killed after timeout); returns its exit code."""
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for t in self._threads:
            t.join(5)
        return self.proc.returncode

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.finish(10)

    def tail(self, n: int = 30) -> str:
        """The last report and log lines, for an assertion message."""
        return "\n".join(["-- report"] + self.lines[-n:] + ["-- library log"] + self.log[-n:])


def write_goal(path, joints, dt_s: float, vel: float = 0.5) -> str:
    """A goal file for `rosi_peer motion`: one point a line, time_from_start (0, dt, 2 dt, ...), vel ratio, joints."""
    with open(path, "w") as fh:
        for i, q in enumerate(joints):
            fh.write(f"{i * dt_s:.6f} {vel} " + " ".join(f"{v:.9f}" for v in q) + "\n")
    return str(path)
