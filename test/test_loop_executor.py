"""LoopExecutor, the executor the node executables spin: it serves what rclpy's does, takes
a ready subscription until it is empty, and sees entities created after it started."""
import pytest
import rclpy
from rclpy.context import Context
from rths_msgs_py.loop_executor import LoopExecutor
from std_msgs.msg import Int32


@pytest.fixture
def ctx(domain_id):
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    rclpy.try_shutdown(context=context)


def spin_until(executor, condition, spins=200):
    for _ in range(spins):
        if condition():
            return True
        executor.spin_once(timeout_sec=0.05)
    return condition()


def test_a_backlog_is_taken_in_one_spin_in_order(ctx):
    """A node behind its publisher acts on the newest message at its next wake-up, not on
    one message per spin."""
    node = rclpy.create_node('taker', context=ctx)
    got = []
    node.create_subscription(Int32, 'backlog', lambda m: got.append(m.data), 100)
    pub = node.create_publisher(Int32, 'backlog', 100)
    executor = LoopExecutor(context=ctx)
    executor.add_node(node)
    executor.spin_once(timeout_sec=0.05)  # built once
    for i in range(50):
        pub.publish(Int32(data=i))
    executor.spin_once(timeout_sec=1.0)
    assert got == list(range(50))
    node.destroy_node()
    executor.shutdown()


def test_entities_created_while_it_spins_are_served(ctx):
    node = rclpy.create_node('growing', context=ctx)
    ticks = []
    node.create_timer(0.01, lambda: ticks.append('first'))
    executor = LoopExecutor(context=ctx)
    executor.add_node(node)
    assert spin_until(executor, lambda: ticks)
    node.create_timer(0.01, lambda: ticks.append('second'))  # rclpy wakes the executor
    got = []
    node.create_subscription(Int32, 'later', lambda m: got.append(m.data), 10)
    pub = node.create_publisher(Int32, 'later', 10)
    pub.publish(Int32(data=7))
    assert spin_until(executor, lambda: 'second' in ticks and got == [7])
    node.destroy_node()
    executor.shutdown()


def test_a_node_with_service_clients_is_refused(ctx):
    from rcl_interfaces.srv import GetParameters
    node = rclpy.create_node('asks', context=ctx)
    node.create_client(GetParameters, 'somewhere/get_parameters')
    executor = LoopExecutor(context=ctx)
    executor.add_node(node)
    with pytest.raises(TypeError, match='no service clients'):
        executor.spin_once(timeout_sec=0.01)
    node.destroy_node()
    executor.shutdown()


def test_a_callback_may_destroy_an_entity_that_is_ready_in_the_same_wait(ctx):
    """What the NS does at the start (its start-up timer destroys the recorder-readiness
    subscription): the destroyed subscription, ready in the same wait, is not taken from
    (rcl: 'subscription pointer is invalid'); the other ready one is served at the next spin."""
    import time
    node = rclpy.create_node('pruning', context=ctx)
    got = {'doomed': [], 'kept': []}
    doomed = node.create_subscription(Int32, 'doomed', lambda m: got['doomed'].append(m.data), 10)
    node.create_subscription(Int32, 'kept', lambda m: got['kept'].append(m.data), 10)
    pubs = {topic: node.create_publisher(Int32, topic, 10) for topic in ('doomed', 'kept')}

    def prune():
        node.destroy_timer(timer)
        node.destroy_subscription(doomed)
    timer = node.create_timer(0.001, prune)
    executor = LoopExecutor(context=ctx)
    executor.add_node(node)
    for pub in pubs.values():
        pub.publish(Int32(data=1))
    time.sleep(0.05)  # the timer is due and both messages wait: one wait has all three
    assert spin_until(executor, lambda: got['kept'] == [1])
    assert got['doomed'] == [] and list(node.subscriptions) != [doomed]
    node.destroy_node()
    executor.shutdown()


def test_services_wait_only_every_housekeeping_period_and_are_still_answered(ctx):
    """A loop node polls its executor many times a period: its services and QoS events are
    waited on once per LoopExecutor.HOUSEKEEPING (each entity in a wait costs), and a
    request is answered all the same, within a few of those periods."""
    import threading
    import time

    from rcl_interfaces.srv import GetParameters
    from rclpy.executors import SingleThreadedExecutor

    node = rclpy.create_node('polled', context=ctx)  # with its parameter services
    node.declare_parameter('answer', 42)
    executor = LoopExecutor(context=ctx)
    executor.add_node(node)
    executor.spin_once(timeout_sec=0.0)
    wait_set = executor._entities[0]
    added = []
    executor._entities = (_CountingWaitSet(wait_set, added),) + executor._entities[1:]
    services = len(list(node.services))
    t = time.monotonic()
    for _ in range(2000):
        executor.spin_once(timeout_sec=0.0)
    elapsed = time.monotonic() - t
    assert services >= 6
    waits_with_services = len(added) / services
    assert waits_with_services <= elapsed / LoopExecutor.HOUSEKEEPING + 2, (added, elapsed)

    asker = rclpy.create_node('asker', context=ctx)
    client = asker.create_client(GetParameters, '/polled/get_parameters')
    other = SingleThreadedExecutor(context=ctx)
    other.add_node(asker)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [other.spin_once(0.01) for _ in iter(
        stop.is_set, True)], daemon=True)
    spinner.start()
    try:
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(GetParameters.Request(names=['answer']))
        t = time.monotonic()
        while not future.done() and time.monotonic() - t < 5.0:
            executor.spin_once(timeout_sec=0.0)
        assert future.done() and future.result().values[0].integer_value == 42
    finally:
        stop.set()
        spinner.join()
        asker.destroy_node()
        node.destroy_node()
        executor.shutdown()
        other.shutdown()


class _CountingWaitSet:
    """A wait set that counts the services added to it (the rest passes through)."""

    def __init__(self, inner, added):
        self._inner, self._added = inner, added

    def add_service(self, handle):
        self._added.append(handle)
        return self._inner.add_service(handle)

    def __getattr__(self, name):
        return getattr(self._inner, name)
