"""Run a graph without launch: each node a ``ros2 run`` process, started in order, stopped in reverse.

``GraphRunner(load_graph("sim")).start()`` writes the graph's resolved parameters to one
``--params-file`` in a per-run temporary directory and starts each node as

    ros2 run PKG EXE --ros-args -r __ns:=/tentacle -r __node:=NAME --params-file RUN_DIR/params.yaml [-r FROM:=TO ...]

waiting until it is up (visible in the ROS graph from the runner's own rclpy node, plus its
``Ready`` rule: a log line, a file) before starting the next. Every line a node writes is
passed on as ``[NAME] line`` (its stdout to stdout, its stderr to stderr). ``stop()`` stops
the nodes in reverse order, each with SIGINT, SIGTERM after ``sigint_grace_s``, SIGKILL after
``sigterm_grace_s`` more, sent to the node's process group (each node is started in its own
session, so a ``ros2 run`` wrapper that forks, as ros2cli's does, and its child both get it),
and only counts a node as gone when its process has exited and nothing is left in its
group.

Processes: the wheel-only ``ros2`` execs the executable and the ROS wheels' bootstrap
re-executes Python with execve, so here the PID started is the node's own process (the
tests check it with ``ps``); with ros2cli it is the wrapper's, hence the process groups.

No process is left behind: start-up failing half way stops what was started before the
error is raised; SIGINT, SIGTERM and SIGHUP to the runner stop the graph (inside
``start``/``wait``/``stop`` they are noted and acted on at once, and a repeated one skips
the rest of the current node's grace period; elsewhere, while the graph
runs, they raise KeyboardInterrupt in the main thread, so a ``with GraphRunner(...)`` block
unwinds and stops it); an ``atexit`` hook stops a graph still running at exit; and, where
util-linux ``setpriv`` exists and the nodes are started from the main thread, each node gets
SIGTERM from the kernel if the runner dies without cleaning up (SIGKILL), and the run's
temporary directory is removed by a small child that outlives it (:func:`remove_when_gone`).
Signal handlers
can only be installed from the main thread: started from another thread, the caller owns
signal handling.
"""
from __future__ import annotations

import atexit
import collections
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable

import yaml

from .graphs import Graph, GraphNode, dds_profile

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

# Exit statuses of the runner (the CLI exits with them; ``GraphRunner.exit_status``).
EXIT_OK = 0            # stopped on request (signal or stop()), every node exited with 0
EXIT_USAGE = 2         # bad graph, node or parameter: nothing was started
EXIT_NODE_EXITED = 3   # a node exited on its own (start-up or running); the rest was stopped
EXIT_NOT_UP = 4        # a node did not come up within its timeout; everything was stopped
EXIT_UNCLEAN_STOP = 5  # stopped on request, but a node exited non-zero (or had to be killed)


class RunnerError(RuntimeError):
    exit_status = 1


class NodeExited(RunnerError):
    """A node's process ended although no stop was asked for."""
    exit_status = EXIT_NODE_EXITED

    def __init__(self, node: str, code: int, during_start: bool):
        self.node, self.code, self.during_start = node, code, during_start
        super().__init__(f"node {node} exited with code {describe_code(code)}"
                         + (" while starting" if during_start else ""))


class NodeNotUp(RunnerError):
    exit_status = EXIT_NOT_UP

    def __init__(self, node: str, timeout: float, missing: list[str]):
        self.node, self.timeout, self.missing = node, timeout, missing
        super().__init__(f"node {node} not up after {timeout:g} s (still waiting for: {', '.join(missing)})")


class StopRequested(KeyboardInterrupt):
    """A stop signal arrived (raised by ``start`` after the started nodes were stopped, or
    in the caller's code while the graph runs). A KeyboardInterrupt, so ``except
    Exception`` does not swallow it; ``signum`` says which (a command exits 128 + signum)."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(f"{signal.Signals(signum).name} received")


_REAPER = "import shutil, sys; sys.stdin.buffer.read(); shutil.rmtree(sys.argv[1], ignore_errors=True)"


def remove_when_gone(directory: Path) -> subprocess.Popen:
    """A child that removes ``directory`` once this process is gone, however it goes (a
    SIGKILL runs no ``finally``): it reads its stdin, a pipe only this process holds, to
    EOF. In a session of its own, so a Ctrl-C to our process group does not end it first."""
    return subprocess.Popen([sys.executable, "-c", _REAPER, str(directory)], stdin=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            close_fds=True)


def describe_code(code: int | None) -> str:
    if code is None:
        return "unknown (still running)"
    if code < 0:
        try:
            return f"{code} (killed by {signal.Signals(-code).name})"
        except ValueError:
            return str(code)
    return str(code)


def ros2_executable() -> str:
    found = shutil.which("ros2") or str(Path(sys.prefix) / "bin" / "ros2")
    if not os.path.exists(found):
        raise RunnerError("no ros2 command: run tools/setup.sh (or source a ROS 2 install)")
    return found


def _group_alive(pgid: int) -> bool:
    """Whether any live (non-zombie) process is in process group ``pgid``."""
    try:
        entries = os.listdir("/proc")
    except OSError:   # no procfs: ask the kernel (zombies count as alive there)
        try:
            os.killpg(pgid, 0)
            return True
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rfind(b")") + 2:].split()   # after "pid (comm) "
        if len(fields) > 2 and fields[2] == str(pgid).encode() and fields[0] != b"Z":
            return True
    return False


def write_params_file(path: Path, namespace: str, params: dict[str, dict]) -> set[str]:
    """One ROS parameter file with a section per node (fully qualified name); returns the
    nodes that have a section.

    An empty list is left out (the node's default applies): ROS parameter files give an
    empty list no type, so a node would read it as unset (None).
    """
    doc = {}
    for node, values in params.items():
        kept = {}
        for key, value in values.items():
            if value is None:
                raise RunnerError(f"parameter {node}.{key} has no value")
            if isinstance(value, (list, tuple)) and not value:
                continue
            kept[key] = list(value) if isinstance(value, tuple) else value
        if kept:
            doc[f"{namespace}/{node}"] = {"ros__parameters": kept}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return {key.rsplit("/", 1)[1] for key in doc}


class _NodeProcess:
    def __init__(self, gnode: GraphNode, popen: subprocess.Popen, sigint_ignored: bool):
        self.gnode = gnode
        self.name = gnode.name
        self.popen = popen
        self.pid = popen.pid
        self.pgid = popen.pid          # start_new_session: the node leads its own group
        self.sigint_ignored = sigint_ignored
        self.started = time.monotonic()
        self.lines: collections.deque[str] = collections.deque(maxlen=2000)
        self.line_count = 0
        self.changed = threading.Condition()
        ready = gnode.spec.ready.log
        self.ready_re = re.compile(ready) if ready else None
        self.ready_line = threading.Event()
        self.readers: list[threading.Thread] = []
        self.up = False
        self.code: int | None = None
        self.stopped_by: str | None = None

    def gone(self) -> bool:
        return self.popen.poll() is not None and not _group_alive(self.pgid)


class GraphRunner:
    """Start, watch and stop one graph (one run per instance). A context manager: leaving
    the ``with`` block stops the graph."""

    def __init__(self, graph: Graph, *, cwd: str | Path | None = None, env: dict | None = None,
                 run_dir: str | Path | None = None, sigint_grace_s: float = 10.0,
                 sigterm_grace_s: float = 5.0,
                 on_line: Callable[[str, str, str], None] | None = None,
                 log: Callable[[str], None] | None = None):
        """``cwd``: working directory of the nodes (relative paths in parameters resolve
        there; default: the runner's). ``env``: added to the runner's environment.
        ``run_dir``: where the run's parameter file and temporary paths go (default: a new
        temporary directory, removed at stop). ``on_line(node, 'stdout'|'stderr', line)``:
        replaces the default echo ``[node] line``. ``log(message)``: the runner's own lines
        (default: ``bringup: message`` on stderr)."""
        self.graph = graph
        self.cwd = str(cwd) if cwd is not None else None
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(dds_profile()))
        self._own_run_dir = run_dir is None
        self.run_dir: Path | None = Path(run_dir) if run_dir is not None else None
        self.sigint_grace_s, self.sigterm_grace_s = sigint_grace_s, sigterm_grace_s
        self._on_line = on_line or self._echo
        self._log = log or (lambda message: self._write(sys.stderr, f"bringup: {message}"))
        self._write_lock = threading.Lock()
        self._procs: list[_NodeProcess] = []
        self._state_lock = threading.RLock()
        self._started = self._stopped = False
        self._busy = 0
        self._old_handlers: dict[int, object] = {}
        self.stop_signal: int | None = None            # the first stop signal received
        self._signals = 0                              # how many arrived (a repeat hurries the stop)
        self.died: tuple[str, int] | None = None        # (node, exit code) of a node that exited on its own
        self.not_up: str | None = None
        self.exit_codes: dict[str, int | None] = {}
        self.exit_status: int | None = None
        self.params: dict[str, dict] = {}     # resolved parameters of each node (set by start)
        self._with_params: set[str] = set()
        self._ctx = self._ros = None
        self._reaper: subprocess.Popen | None = None

    # --- public API -------------------------------------------------------------------
    def __enter__(self) -> "GraphRunner":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def pids(self) -> dict[str, int]:
        """PID of every node started (the node's own process in this set-up)."""
        return {p.name: p.pid for p in self._procs}

    def output(self, node: str) -> list[str]:
        """The node's last lines (stdout and stderr, up to 2000)."""
        return list(self._proc(node).lines)

    def wait_for_output(self, node: str, pattern: str, timeout: float = 10.0) -> re.Match:
        """The first line of ``node`` (already written or to come) matching ``pattern``."""
        proc, regex = self._proc(node), re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        with proc.changed:
            while True:
                lines = list(proc.lines)[max(0, len(proc.lines) - (proc.line_count - seen)):]
                seen = proc.line_count
                for line in lines:
                    if m := regex.search(line):
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no line of {node} matched {pattern!r} within {timeout:g} s")
                proc.changed.wait(min(left, 0.1))

    def poll(self) -> tuple[str, int] | None:
        """(node, exit code) of the first started node whose process has ended, else None."""
        for p in self._procs:
            code = p.popen.poll()
            if code is not None:
                return p.name, code
        return None

    def start(self, timeout: float = 30.0) -> None:
        """Start every node in order; ``timeout``: seconds each node may take to be up
        (a node's ``Ready.timeout`` replaces it). Raises NodeExited, NodeNotUp or
        StopRequested after stopping what was started."""
        with self._state_lock:
            if self._started:
                raise RunnerError("a GraphRunner runs its graph once; make a new one")
            self._started = True
        self._busy += 1
        try:
            self._install_signal_handlers()
            atexit.register(self.stop)
            if self.run_dir is None:
                self.run_dir = Path(tempfile.mkdtemp(prefix=f"tentacle_bringup_{self.graph.name}_"))
                self._reaper = remove_when_gone(self.run_dir)
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self.params = self.graph.resolve(self.run_dir)
            params_path = self.run_dir / "params.yaml"
            self._with_params = write_params_file(params_path, self.graph.namespace, self.params)
            self._open_ros()
            ros2 = ros2_executable()
            t0 = time.monotonic()
            for gnode in self.graph.nodes:
                self._check_stop_signal()
                proc = self._spawn(ros2, gnode, params_path)
                self._wait_up(proc, gnode.spec.ready.timeout or timeout)
            self._log(f"graph {self.graph.name} up in {time.monotonic() - t0:.1f} s: "
                      + ", ".join(f"{p.name} (pid {p.pid})" for p in self._procs))
        except NodeExited as exc:
            self.died = (exc.node, exc.code)
            self._log(f"node {exc.node} exited with code {describe_code(exc.code)}; stopping the graph")
            self.stop()
            raise
        except NodeNotUp as exc:
            self.not_up = exc.node
            self._log(f"{exc}; stopping the graph")
            self.stop()
            raise
        except BaseException:
            self.stop()
            raise
        finally:
            self._busy -= 1

    def wait(self, timeout: float | None = None) -> int | None:
        """Block until a stop signal (SIGINT, SIGTERM, SIGHUP) or until a node exits, then
        stop the graph and return the exit status (EXIT_*). With ``timeout``: None if it
        passed with the graph still running."""
        deadline = None if timeout is None else time.monotonic() + timeout
        self._busy += 1
        try:
            while True:
                if self._stopped:
                    return self.exit_status
                if self.stop_signal is not None:
                    self._log(f"{signal.Signals(self.stop_signal).name} received; stopping the graph")
                    self.stop()
                    return self.exit_status
                died = self.poll()
                if died is not None:
                    self.died = died
                    self._log(f"node {died[0]} exited with code {describe_code(died[1])}; stopping the graph")
                    self.stop()
                    return self.exit_status
                if deadline is not None and time.monotonic() >= deadline:
                    return None
                time.sleep(0.05)
        finally:
            self._busy -= 1

    def stop(self) -> dict[str, int | None]:
        """Stop every started node in reverse order (SIGINT, then SIGTERM, then SIGKILL to
        its process group) and wait until each is gone; returns {node: exit code}
        (negative: killed by that signal). Idempotent."""
        with self._state_lock:
            if self._stopped or not self._started:
                return self.exit_codes
            self._stopped = True
        self._busy += 1
        try:
            for proc in reversed(self._procs):
                self._stop_one(proc)
                self.exit_codes[proc.name] = proc.code
            for proc in self._procs:
                for reader in proc.readers:
                    reader.join(timeout=2.0)
            self._close_ros()
            if self._own_run_dir and self.run_dir is not None:
                shutil.rmtree(self.run_dir, ignore_errors=True)
                if self._reaper is not None:
                    self._reaper.stdin.close()  # it finds the directory gone and exits
                    self._reaper.wait()
            # a node stopped before it was up (start-up interrupted) may well exit non-zero
            unclean = [p for p in self._procs if p.up and p.code != 0
                       and (self.died is None or p.name != self.died[0])]
            if self.died is not None:
                self.exit_status = EXIT_NODE_EXITED
            elif self.not_up is not None:
                self.exit_status = EXIT_NOT_UP
            elif unclean:
                self.exit_status = EXIT_UNCLEAN_STOP
            else:
                self.exit_status = EXIT_OK
            if self._procs:
                self._log("stopped: " + ", ".join(
                    f"{p.name} exit code {describe_code(p.code)}" + (f" after {p.stopped_by}" if p.stopped_by else "")
                    for p in reversed(self._procs)))
            return self.exit_codes
        finally:
            self._busy -= 1
            self._restore_signal_handlers()
            atexit.unregister(self.stop)

    # --- processes --------------------------------------------------------------------
    def _spawn(self, ros2: str, gnode: GraphNode, params_path: Path) -> _NodeProcess:
        spec = gnode.spec
        cmd = [ros2, "run", spec.package, spec.executable, "--ros-args",
               "-r", f"__ns:={self.graph.namespace}", "-r", f"__node:={spec.name}"]
        if gnode.name in self._with_params:
            cmd += ["--params-file", str(params_path)]
        for src, dst in spec.remappings:
            cmd += ["-r", f"{src}:={dst}"]
        in_main = threading.current_thread() is threading.main_thread()
        setpriv = shutil.which("setpriv") if sys.platform.startswith("linux") and in_main else None
        # the kernel sends SIGTERM to the node if the runner dies without stopping it;
        # setpriv execs the command (same PID). Only from the main thread: the signal
        # follows the death of the thread that started the process.
        prefix = [setpriv, "--pdeathsig", "TERM", "--"] if setpriv else []
        # A node inherits an ignored SIGINT (a background job of a non-interactive shell);
        # a handled one is reset to the default at exec. Stop such a node with SIGTERM.
        sigint_ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        self._log(f"starting {spec.name}: {' '.join(cmd[1:] if cmd[0] == ros2 else cmd)}")
        popen = subprocess.Popen(prefix + cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, cwd=self.cwd, env=self.env, start_new_session=True)
        proc = _NodeProcess(gnode, popen, sigint_ignored)
        self._procs.append(proc)
        for stream, label in ((popen.stdout, "stdout"), (popen.stderr, "stderr")):
            reader = threading.Thread(target=self._read, args=(proc, stream, label),
                                      name=f"bringup-{proc.name}-{label}", daemon=True)
            reader.start()
            proc.readers.append(reader)
        return proc

    def _wait_up(self, proc: _NodeProcess, timeout: float) -> None:
        spec = proc.gnode.spec
        ns = self.graph.namespace
        link = None
        if spec.ready.file_param is not None:
            link = self.params.get(proc.name, {}).get(spec.ready.file_param)
            if not link:
                raise RunnerError(f"{proc.name}: readiness needs parameter {spec.ready.file_param}, which is not set")
            link = Path(self.cwd or ".") / str(link)
        deadline = proc.started + timeout
        while True:
            self._check_stop_signal()
            code = proc.popen.poll()
            if code is not None:
                raise NodeExited(proc.name, code, during_start=True)
            missing = []
            try:
                names = self._ros.get_node_names_and_namespaces()
            except Exception:
                # rclpy's own signal handler (installed by another rclpy.init in this
                # process) shuts every context down on SIGINT, this one's too
                self._check_stop_signal()
                raise
            if (proc.name, ns) not in names:
                missing.append(f"{ns}/{proc.name} in the ROS graph")
            if proc.ready_re is not None and not proc.ready_line.is_set():
                missing.append(f"a line matching {proc.ready_re.pattern!r}")
            if link is not None and not os.path.exists(link):
                missing.append(f"{link} to exist")
            if not missing:
                proc.up = True
                self._log(f"{proc.name} up (pid {proc.pid}, {time.monotonic() - proc.started:.1f} s)")
                return
            if time.monotonic() >= deadline:
                raise NodeNotUp(proc.name, timeout, missing)
            time.sleep(0.05)

    def _stop_one(self, proc: _NodeProcess) -> None:
        steps = [(signal.SIGINT, self.sigint_grace_s), (signal.SIGTERM, self.sigterm_grace_s),
                 (signal.SIGKILL, 5.0)]
        if proc.sigint_ignored:
            steps = steps[1:]
        for sig, grace in steps:
            if proc.gone():
                break
            if sig != steps[0][0]:
                self._log(f"{proc.name} still running; sending {sig.name}")
            proc.stopped_by = sig.name if sig != signal.SIGINT else None
            try:
                os.killpg(proc.pgid, sig)
            except ProcessLookupError:
                pass
            deadline, signals = time.monotonic() + grace, self._signals
            # a further stop signal to the runner (Ctrl-C again) cuts the grace period short
            while time.monotonic() < deadline and not proc.gone() and self._signals == signals:
                time.sleep(0.02)
        if not proc.gone():
            self._log(f"{proc.name}: process group {proc.pgid} still has processes after SIGKILL")
        proc.code = proc.popen.poll()

    def _read(self, proc: _NodeProcess, stream, label: str) -> None:
        try:
            for raw in iter(stream.readline, b""):
                line = raw.decode(errors="replace").rstrip("\r\n")
                with proc.changed:
                    proc.lines.append(line)
                    proc.line_count += 1
                    proc.changed.notify_all()
                if proc.ready_re is not None and not proc.ready_line.is_set() and proc.ready_re.search(line):
                    proc.ready_line.set()
                try:
                    self._on_line(proc.name, label, line)
                except Exception:   # a broken consumer must not stop the reading (a full pipe blocks the node)
                    pass
        finally:
            stream.close()

    def _echo(self, node: str, label: str, line: str) -> None:
        self._write(sys.stdout if label == "stdout" else sys.stderr, f"[{node}] {line}")

    def _write(self, stream, text: str) -> None:
        with self._write_lock:
            try:
                stream.write(text + "\n")
                stream.flush()
            except (OSError, ValueError):   # closed terminal or pipe: keep running
                pass

    def _proc(self, node: str) -> _NodeProcess:
        for p in self._procs:
            if p.name == node:
                return p
        raise KeyError(f"node {node!r} was not started")

    # --- the runner's own ROS node (graph view) --------------------------------------
    def _open_ros(self) -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        self._ctx = rclpy.Context()
        # no rclpy signal handlers: the runner's own decide what a signal does
        rclpy.init(args=[], context=self._ctx, signal_handler_options=SignalHandlerOptions.NO)
        self._ros = rclpy.create_node(f"_tentacle_bringup_{os.getpid()}", context=self._ctx,
                                      start_parameter_services=False, enable_rosout=False)

    def _close_ros(self) -> None:
        if self._ros is not None:
            self._ros.destroy_node()
            self._ros = None
        if self._ctx is not None:
            self._ctx.try_shutdown()
            self._ctx = None

    # --- signals ----------------------------------------------------------------------
    def _install_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in STOP_SIGNALS:
            self._old_handlers[sig] = signal.signal(sig, self._on_signal)

    def _restore_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig, old in self._old_handlers.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        self._old_handlers.clear()

    def _on_signal(self, signum, frame) -> None:
        self._signals += 1
        first = self.stop_signal is None
        if first:
            self.stop_signal = signum
        if first and self._busy == 0 and not self._stopped:
            # the graph runs and the caller's code has control: unwind it like Ctrl-C
            raise StopRequested(signum)

    def _check_stop_signal(self) -> None:
        if self.stop_signal is not None:
            self._log(f"{signal.Signals(self.stop_signal).name} received while starting; stopping the graph")
            raise StopRequested(self.stop_signal)
