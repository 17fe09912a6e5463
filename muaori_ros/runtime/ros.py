"""RosRuntime: the Runtime port on one rclpy node (ROS 2 Jazzy API).

Messages cross the boundary as CDR bytes: publishers publish the bytes rosbags serialised,
subscriptions are `raw=True`, and service and action parts go through
`rclpy.serialization`. So the shells keep the typestore's dataclasses and ROS gets exactly
its own wire format; the rclpy classes are only needed for type support (imported by name:
`pkg/msg/Name` is `pkg.msg.Name`, so nothing beyond rclpy and the interface packages is needed).

Threads: the node spins on a single-threaded executor (rclpy's cheapest per message, and it
serves every entity that one wait finds ready before it waits again, so a timer that is due at
every wait cannot starve the subscriptions), in a thread of its own that blocks in rcl until
there is work: an idle node does not wake. An action's execute callback must block until the
shell finishes the goal, so action servers live on a companion node, `<node>_actions`, spun by
a multi-threaded executor in a thread of its own. Shell callbacks from both run one at a time
(a lock), as in the local runtime.
`use_sim_time` is rclpy's own parameter: the node clock follows /clock when it is set.

Shutdown: rclpy's own signal handlers are not installed (they would shut the context down
before our shutdown callbacks could publish a pump stop). Ctrl-C and SIGTERM (which
`ros2 launch` sends after SIGINT) only wake the main thread, which waits for nothing else, on a
pipe the signal is written to in whichever thread takes it (`_StopSignals`); `run_node` then runs the shell's shutdown callbacks while the
context is still valid, aborts every goal still open, and only then shuts the executor down
(with a timeout), destroys the node and the context.
"""
from __future__ import annotations

import difflib
import faulthandler
import importlib
import os
import select
import signal
import sys
import threading
import time
from typing import Any, Callable

import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions
from rcl_interfaces.msg import ParameterDescriptor

from .. import units
from ..errors import MessageError, MuaoriError, ParameterError
from ..io import messages
from .lifeline import bind_to_parent
from .params import command_line_overrides, undeclared_overrides, unknown_parameter_message
from .port import ActionSpec, FinishVerbs, ServiceSpec, Topic
from .qos import Qos

SERVICE_WAIT_S = 2.0              # a server not discovered this soon counts as absent
SERVICE_RESPONSE_TIMEOUT_S = 30.0  # a call unanswered this long has failed
EXECUTOR_SHUTDOWN_TIMEOUT_S = 5.0  # in-flight callbacks get this long to return at shutdown
RESULT_GRACE_S = 0.2              # for the results of goals aborted at shutdown to go out
STACK_DUMP_SIGNAL = signal.SIGUSR1  # a node prints its threads' stacks on it (faulthandler)


def interface_class(typename: str) -> Any:
    """The generated rclpy class of "pkg/msg/Name" (also srv and action): `pkg.msg.Name`."""
    package, kind, name = typename.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError) as exc:
        raise MuaoriError(f"ROS interface {typename} is not available ({exc}); "
                          "run `muaori ros setup` to build muaori_msgs") from exc


def ros_qos(qos: Qos, depth: int | None = None) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=qos.depth if depth is None else depth,
        reliability=(ReliabilityPolicy.RELIABLE if qos.reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if qos.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE))


def _to_ours(ros_message: Any, typename: str) -> Any:
    return messages.deserialize(serialize_message(ros_message), typename)


def _to_ros(message: Any, ros_type: Any) -> Any:
    return deserialize_message(messages.serialize(message), ros_type)


class _Publisher:
    def __init__(self, publisher: Any, topic: Topic):
        self._publisher, self.topic = publisher, topic

    def publish(self, message: Any) -> None:
        self._publisher.publish(messages.serialize(message, self.topic.type))


class _Timer:
    """A node timer; cancelling destroys it, so the executor no longer waits on it."""

    def __init__(self, node: Node, timer: Any):
        self._node, self._timer = node, timer

    def cancel(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._node.destroy_timer(self._timer)
            self._timer = None


class _GoalHandle(FinishVerbs):
    def __init__(self, ros_handle: Any, spec: ActionSpec, action_type: Any):
        self._ros, self._spec, self._type = ros_handle, spec, action_type
        self.goal = _to_ours(ros_handle.request, f"{spec.type}_Goal")
        self.outcome: tuple[str, Any] | None = None
        self.done = threading.Event()

    @property
    def cancel_requested(self) -> bool:
        return self._ros.is_cancel_requested

    @property
    def active(self) -> bool:
        return self.outcome is None and self._ros.is_active

    def publish_feedback(self, feedback: Any) -> None:
        self._ros.publish_feedback(_to_ros(feedback, self._type.Feedback))

    def _finish(self, status: str, result: Any) -> None:
        self.outcome = (status, _to_ros(result, self._type.Result))
        self.done.set()

    def abandon(self) -> bool:
        """Abort a goal the shell never finished (node shutting down); True if it was open."""
        if self.outcome is not None:
            return False
        self.outcome = ("aborted", self._type.Result())
        self.done.set()
        return True


class RosRuntime:
    def __init__(self, node: Node):
        self._node = node
        self.node_name = node.get_name()
        self.logger = node.get_logger()
        self._lock = threading.RLock()
        self._action_node: Node | None = None
        self._action_executor: MultiThreadedExecutor | None = None
        self._action_thread: threading.Thread | None = None
        self._clients: dict[str, Any] = {}
        self._open_goals: set[_GoalHandle] = set()
        self._keep: list[Any] = []   # rclpy entities live as long as the runtime
        self.shutdown_callbacks: list[Callable[[], None]] = []

    def _guard(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        def guarded(*args):
            with self._lock:
                return callback(*args)
        return guarded

    def now_s(self) -> float:
        return units.ns_to_seconds(self._node.get_clock().now().nanoseconds)

    def monotonic_s(self) -> float:
        return time.monotonic()

    def parameter(self, name: str, default: Any, description: str) -> Any:
        if self._node.has_parameter(name):   # rclpy's own, such as use_sim_time
            return self._node.get_parameter(name).value
        descriptor = ParameterDescriptor(description=description)
        try:
            return self._node.declare_parameter(name, default, descriptor).value
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ParameterError(f"node {self.node_name}: parameter {name!r}: {exc}") from exc

    def publisher(self, topic: Topic) -> _Publisher:
        publisher = self._node.create_publisher(interface_class(topic.type), topic.name,
                                                ros_qos(topic.qos, topic.qos.publisher_depth))
        self._keep.append(publisher)
        return _Publisher(publisher, topic)

    def subscription(self, topic: Topic, callback: Callable[[Any], None]) -> None:
        guarded = self._guard(callback)
        self._keep.append(self._node.create_subscription(
            interface_class(topic.type), topic.name,
            lambda data: guarded(messages.deserialize(data, topic.type)),
            ros_qos(topic.qos), callback_group=MutuallyExclusiveCallbackGroup(), raw=True))

    def raw_subscription(self, topic: Topic, callback: Callable[[bytes], None]) -> None:
        # rclpy hands a raw subscription's callback the serialized message as bytes: the CDR
        # the publisher sent, which is what the local runtime delivers too.
        self._keep.append(self._node.create_subscription(
            interface_class(topic.type), topic.name, self._guard(lambda data: callback(bytes(data))),
            ros_qos(topic.qos), callback_group=MutuallyExclusiveCallbackGroup(), raw=True))

    def timer(self, period_s: float, callback: Callable[[], None]) -> "_Timer":
        guarded = self._guard(callback)
        # no arguments: rclpy hands a TimerInfo to a callback that takes one
        timer = self._node.create_timer(period_s, lambda: guarded(),
                                        callback_group=MutuallyExclusiveCallbackGroup())
        return _Timer(self._node, timer)

    def service(self, spec: ServiceSpec, callback: Callable[[Any], Any]) -> None:
        service_type = interface_class(spec.type)
        guarded = self._guard(callback)

        def handle(request, response):
            del response  # the shell builds its own; rclpy takes whatever we return
            answer = guarded(_to_ours(request, f"{spec.type}_Request"))
            return _to_ros(answer, service_type.Response)
        self._keep.append(self._node.create_service(service_type, spec.name, handle,
                                                    callback_group=MutuallyExclusiveCallbackGroup()))

    def call_service(self, spec: ServiceSpec, request: Any, on_response: Callable[[Any], None],
                     on_failure: Callable[[str], None] | None = None) -> None:
        """Asynchronous call. A server that is not there, a call that fails or stays unanswered
        goes to `on_failure(reason)`; without one, a missing server raises MessageError (as in
        the local runtime) and a lost call is logged."""
        service_type = interface_class(spec.type)
        if spec.name not in self._clients:
            self._clients[spec.name] = self._node.create_client(service_type, spec.name,
                                                                callback_group=MutuallyExclusiveCallbackGroup())
        client = self._clients[spec.name]

        def fail(reason: str) -> None:
            if on_failure is None:
                self.logger.error(reason)
            else:
                with self._lock:
                    on_failure(reason)

        # wait_for_service only sleeps and polls discovery (it needs no spinning), so it is safe
        # inside a callback; it holds the shell lock for at most SERVICE_WAIT_S.
        if not client.wait_for_service(timeout_sec=SERVICE_WAIT_S):
            reason = f"service {spec.name} has no server"
            if on_failure is None:
                raise MessageError(reason)
            fail(reason)
            return
        future = client.call_async(_to_ros(request, service_type.Request))
        timeout: list[Any] = []

        def on_done(done: Any) -> None:
            for timer in timeout:
                timer.cancel()
                self._node.destroy_timer(timer)
            if done.cancelled():
                return   # the timeout below already reported it
            error = done.exception()   # checked first: result() re-raises it
            response = None if error is not None else done.result()
            if response is None:
                fail(f"service {spec.name} failed: {error or 'no response'}")
                return
            with self._lock:
                on_response(_to_ours(response, f"{spec.type}_Response"))

        def on_timeout() -> None:
            for timer in timeout:
                timer.cancel()
            if future.done():
                return
            client.remove_pending_request(future)
            future.cancel()
            fail(f"service {spec.name} did not answer within {SERVICE_RESPONSE_TIMEOUT_S:g} s")

        timeout.append(self._node.create_timer(SERVICE_RESPONSE_TIMEOUT_S, on_timeout,
                                               callback_group=MutuallyExclusiveCallbackGroup()))
        future.add_done_callback(on_done)

    def action_server(self, spec: ActionSpec, on_goal: Callable[[Any], None],
                      accept: Callable[[Any], str | None] | None = None) -> None:
        action_type = interface_class(spec.type)

        def answer(request) -> GoalResponse:
            if accept is None:
                return GoalResponse.ACCEPT
            with self._lock:
                reason = accept(_to_ours(request, f"{spec.type}_Goal"))
            return GoalResponse.ACCEPT if reason is None else GoalResponse.REJECT

        def execute(ros_handle):
            handle = _GoalHandle(ros_handle, spec, action_type)
            with self._lock:
                self._open_goals.add(handle)
                try:
                    on_goal(handle)
                except MuaoriError as exc:
                    self.logger.error(f"action {spec.name}: {exc}")
                    handle.abandon()
            try:
                # Released by the shell finishing the goal, or by abort_open_goals at shutdown.
                handle.done.wait()
            finally:
                with self._lock:
                    self._open_goals.discard(handle)
            status, result = handle.outcome
            if status == "succeeded":
                ros_handle.succeed()
            elif status == "canceled" and ros_handle.is_cancel_requested:
                ros_handle.canceled()
            else:
                ros_handle.abort()
            return result

        self._keep.append(ActionServer(
            self._actions_node(), action_type, spec.name, execute_callback=execute,
            goal_callback=answer,
            cancel_callback=lambda goal_handle: CancelResponse.ACCEPT,
            callback_group=ReentrantCallbackGroup()))

    def _actions_node(self) -> Node:
        """The companion node action servers live on, spinning in its own thread."""
        if self._action_node is None:
            context = self._node.context
            # Not under the process's --ros-args: `-r __node:=NAME` (what launch passes) would
            # rename it to the main node's name as well.
            self._action_node = Node(f"{self.node_name}_actions", context=context,
                                     use_global_arguments=False)
            self._action_executor = MultiThreadedExecutor(num_threads=3, context=context)
            self._action_executor.add_node(self._action_node)
            self._action_thread = threading.Thread(target=self._spin_actions, daemon=True,
                                                   name=f"{self.node_name}_actions")
            self._action_thread.start()
        return self._action_node

    def _spin_actions(self) -> None:
        try:
            self._action_executor.spin()
        except ExternalShutdownException:
            pass

    def close_actions(self, timeout_s: float = EXECUTOR_SHUTDOWN_TIMEOUT_S) -> None:
        """Let aborted goals' results reach their clients, then stop the companion node."""
        if self._action_node is None:
            return
        end = time.monotonic() + timeout_s
        while self.has_open_goals() and time.monotonic() < end:
            time.sleep(0.02)
        time.sleep(RESULT_GRACE_S)   # the result responses go out from the executor's threads
        self._action_executor.shutdown(timeout_sec=timeout_s)
        self._action_node.destroy_node()
        self._action_thread.join(timeout=timeout_s)
        self._action_node = None

    def on_shutdown(self, callback: Callable[[], None]) -> None:
        self.shutdown_callbacks.append(callback)

    def run_shutdown_callbacks(self) -> None:
        """Last registered first; each is guarded so one failure does not skip the others."""
        with self._lock:
            for callback in reversed(self.shutdown_callbacks):
                try:
                    callback()
                except Exception as exc:  # noqa: BLE001 - every callback must get its turn
                    self.logger.error(f"shutdown callback failed: {exc!r}")

    def has_open_goals(self) -> bool:
        with self._lock:
            return bool(self._open_goals)

    def abort_open_goals(self) -> int:
        """Abort every goal the shell has not finished, so no execute callback waits forever."""
        with self._lock:
            aborted = [handle for handle in list(self._open_goals) if handle.abandon()]
        for handle in aborted:
            self.logger.warning(f"action goal aborted at shutdown: {handle._spec.name}")
        return len(aborted)


class _StopSignals:
    """SIGINT and SIGTERM ask the node to stop; the main thread waits for that in `wait`.

    A signal sent to the process reaches whichever of its threads the kernel picks -- a node
    has twenty (DDS, the spin thread, action threads), and the main thread is only preferred
    while it has no other signal pending. CPython runs a Python handler only in the main
    thread, and only between bytecodes: a signal taken by another thread while the main thread
    blocks in a lock (`threading.Event.wait`) only raises a flag nobody reads, and the node went
    on running, deaf to every later SIGTERM. So the wait is on a pipe instead: CPython's C
    handler writes each signal's number to the wakeup fd in whatever thread takes it
    (`signal.set_wakeup_fd`), which ends the main thread's `select` at once. The spin thread
    ending writes to the same pipe (`wake`).

    No exception is raised from the handler: a KeyboardInterrupt raised wherever the main thread
    happens to be leaves rclpy in a broken state. Every later signal (Ctrl-C under `ros2 launch`
    reaches a node twice: from the terminal's process group and from launch itself, which then
    escalates to SIGTERM) is only counted, so the shutdown already running is never cut short."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.received = 0
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._write_fd, False)   # set_wakeup_fd's rule: a handler never blocks

    def install(self) -> None:
        signal.set_wakeup_fd(self._write_fd, warn_on_full_buffer=False)
        for signum in self.SIGNALS:
            signal.signal(signum, self._handle)

    def _handle(self, signum, frame) -> None:
        del signum, frame
        self.received += 1

    def wake(self) -> None:
        """Ends `wait` from any thread (the spin thread, when it ends)."""
        try:
            os.write(self._write_fd, b"\0")
        except OSError:       # the pipe is full (a wake-up is already there) or closed
            pass

    def wait(self) -> None:
        """Blocks, without polling, until a stop signal arrives (in any thread) or `wake`.
        (Other signals with a Python handler write to the same pipe: they are passed over.)"""
        stops = {0, *map(int, self.SIGNALS)}
        while True:
            select.select([self._read_fd], [], [])
            if stops & set(os.read(self._read_fd, 64)):
                return

    def close(self) -> None:
        """After the node is down: later signals are ignored, the pipe released."""
        for signum in self.SIGNALS:
            signal.signal(signum, signal.SIG_IGN)
        signal.set_wakeup_fd(-1)
        os.close(self._read_fd)
        os.close(self._write_fd)


def _spin(executor: SingleThreadedExecutor, stop: _StopSignals, failure: list) -> None:
    """The node's callbacks, in a thread of their own: blocked in rcl until there is work, so
    an idle node does not wake. The main thread waits for a stop signal meanwhile (a Python
    signal handler cannot run while the main thread is inside rcl's wait)."""
    try:
        executor.spin()
    except ExternalShutdownException:
        pass
    except BaseException as exc:  # noqa: BLE001 - handed to the main thread, which reports it
        failure.append(exc)
    finally:
        stop.wake()


def process_age_s() -> float | None:
    """Seconds since this process started (Linux /proc), None where that cannot be read."""
    try:
        start_ticks = int(open("/proc/self/stat").read().rsplit(")", 1)[1].split()[19])
        uptime_s = float(open("/proc/uptime").read().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return max(0.0, uptime_s - start_ticks / os.sysconf("SC_CLK_TCK"))


def _unknown_overrides(node: Node, argv: list[str]) -> tuple[list[str], list[str]]:
    """(the overrides addressed to the node it did not declare, what it declared)."""
    addressed, shared = command_line_overrides(argv, node.get_name(), node.get_namespace())
    declared = node.list_parameters([], 0).names
    return undeclared_overrides(addressed, declared, shared), declared


def refuse_unknown_overrides(node: Node, argv: list[str]) -> None:
    """ParameterError if a `-p` or the node's own entry in a `--params-file` names a parameter
    the node did not declare (rclpy would ignore it); shared `/**` names stay allowed."""
    unknown, declared = _unknown_overrides(node, argv)
    if unknown:
        raise ParameterError(unknown_parameter_message(node.get_name(), unknown, declared))


def _typo_first(node: Node, argv: list[str], error: MuaoriError) -> str | None:
    """A node that failed while declaring its parameters (`-p desgin:=...` leaves the estimator
    with no design): the misspelt override named first, as the likely cause; None if there is
    none. Only overrides close to a name declared so far count: the node had not declared all."""
    try:
        unknown, declared = _unknown_overrides(node, argv)
    except MuaoriError:
        return None
    unknown = [name for name in unknown if difflib.get_close_matches(name, declared, n=1)]
    if not unknown:
        return None
    return f"{unknown_parameter_message(node.get_name(), unknown, declared)}, hence: {error}"


def run_node(shell: Callable[[RosRuntime], Any], node_name: str, args: list[str] | None = None) -> int:
    """`ros2 run muaori_ros <node>`: one shell on one node, Jazzy's shutdown pattern.

    Returns the exit status: 0, or 2 after a MuaoriError (bad parameter, device not found),
    which is logged as one line."""
    # `kill -USR1 <pid>` prints every thread's Python stack to the node's log: where a node
    # that never says "ready" (or stops answering) is stuck, without a debugger
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)
    stop = _StopSignals()
    stop.install()        # before rclpy starts its DDS threads: a stop from now on is heard
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    bind_to_parent()      # started by a graph, a test or a launch file: end with it
    node = Node(node_name)
    runtime = RosRuntime(node)
    executor = SingleThreadedExecutor()
    status = 0
    argv = sys.argv if args is None else args
    try:
        try:
            shell(runtime)
        except MuaoriError as exc:
            hinted = _typo_first(node, argv, exc)
            if hinted is None:
                raise
            raise ParameterError(hinted) from exc
        refuse_unknown_overrides(node, argv)
        executor.add_node(node)
        age = process_age_s()
        node.get_logger().info("ready" + ("" if age is None else f", {age:.1f} s after the process started"))
        failure: list = []
        spinner = threading.Thread(target=_spin, args=(executor, stop, failure), daemon=True,
                                   name=f"{node_name}_spin")
        spinner.start()
        stop.wait()
        if failure:
            raise failure[0]
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except MuaoriError as exc:
        node.get_logger().error(str(exc))
        status = 2
    finally:
        # The context is still valid here (no rclpy signal handler shut it down), so the
        # shells' last messages -- the sequencer's pump stop -- are really published.
        runtime.run_shutdown_callbacks()
        runtime.abort_open_goals()
        runtime.close_actions()
        if not executor.shutdown(timeout_sec=EXECUTOR_SHUTDOWN_TIMEOUT_S):
            node.get_logger().warning(
                f"callbacks still running {EXECUTOR_SHUTDOWN_TIMEOUT_S:g} s after shutdown")
        for thread in threading.enumerate():
            if thread.name == f"{node_name}_spin":
                thread.join(timeout=EXECUTOR_SHUTDOWN_TIMEOUT_S)
        node.destroy_node()
        # rclpy installed no handlers, so none to uninstall: uninstalling would put the default
        # ones back, and a second Ctrl-C arriving now would kill the process (exit 130).
        rclpy.try_shutdown(uninstall_handlers=False)
        # The node is down: nothing is left to stop. Python's finalisation would put the default
        # handlers back, and a late signal would then kill the process with 130 or 143.
        stop.close()
    return status
