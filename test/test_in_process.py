"""In-process delivery of the loop's messages (processes: composed): the process's own
subscribers get each message from the queue the LoopExecutor serves, the middleware gets it
after the chain has answered, in order, and the subscriber counts include both."""
import pytest
import rclpy
from rclpy.context import Context
from rclpy.serialization import deserialize_message, serialize_message
from rths_msgs_py import in_process
from rths_msgs_py.in_process import InProcessDelivery, LoopPublisher, subscribe_loop, \
    subscriber_count
from rths_msgs_py.loop_executor import LoopExecutor
from rths_msgs_py.qos import control_loop_qos
from std_msgs.msg import Int32


def test_the_queue_is_served_in_order_and_the_outbox_sent_after_it():
    delivery = InProcessDelivery(['a'])
    order = []

    class Sent:
        def publish(self, msg):
            order.append(('sent', msg))

    sent = Sent()

    def first(raw):  # answers, as a loop node does: queued, then served in the same call
        order.append(('first', raw))
        if raw == b'1':
            delivery.deliver('/a', b'2')
            delivery.send_later(sent, b'2')

    delivery.subscribe('/a', first)
    delivery.subscribe('/a', lambda raw: order.append(('second', raw)))
    delivery.deliver('/a', b'1')
    delivery.send_later(sent, b'1')
    assert delivery.pending and delivery.subscribers('/a') == 2
    delivery.serve(until=float('inf'))
    assert order == [('first', b'1'), ('second', b'1'), ('first', b'2'), ('second', b'2'),
                     ('sent', b'1'), ('sent', b'2')]
    assert not delivery.pending


def test_serving_stops_at_its_time_and_sends_what_was_published():
    """A lock-step chain never empties the queue: serve returns when its time is up, and
    what was published meanwhile goes to the middleware then, not at the end of the run."""
    delivery = InProcessDelivery(['a'])
    sent = []

    class Sent:
        def publish(self, msg):
            sent.append(msg)

    def chain(raw):
        n = int(raw) + 1
        delivery.deliver('/a', b'%d' % n)
        delivery.send_later(Sent(), n)

    delivery.subscribe('/a', chain)
    delivery.deliver('/a', b'0')
    delivery.serve(until=0.0)  # the clock is past it: one callback
    assert sent == [1] and delivery.pending


@pytest.fixture
def ctx(domain_id):
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    in_process.stop_delivering()
    rclpy.try_shutdown(context=context)


def test_a_process_delivers_to_its_own_nodes_and_to_the_middleware(ctx, domain_id):
    """Two nodes of one process under a LoopExecutor with in-process delivery of topic
    ``ping``: the subscriber in the process gets the publisher's bytes without a middleware
    subscription of its own, a subscriber of another participant (the recorder's place) gets
    every message in order, and the publisher counts both."""
    delivery = in_process.deliver_in_process(['ping'])
    talker = rclpy.create_node('talker', context=ctx)
    listener = rclpy.create_node('listener', context=ctx)
    local = []
    assert subscribe_loop(listener, Int32, 'ping', local.append, control_loop_qos()) is None
    pub = LoopPublisher(talker, Int32, 'ping', control_loop_qos())
    executor = LoopExecutor(context=ctx, in_process=delivery)
    executor.add_node(talker)
    executor.add_node(listener)

    other = Context()
    rclpy.init(context=other, domain_id=domain_id)
    remote_node = rclpy.create_node('recorder', context=other)
    remote = []
    remote_node.create_subscription(Int32, 'ping', lambda raw: remote.append(raw),
                                    control_loop_qos(), raw=True)
    remote_executor = LoopExecutor(context=other)
    remote_executor.add_node(remote_node)
    try:
        for _ in range(200):
            if pub.get_subscription_count() == 2:
                break
            executor.spin_once(timeout_sec=0.05)
            remote_executor.spin_once(timeout_sec=0.01)
        assert pub.get_subscription_count() == 2  # the recorder's and the listener's
        assert talker.count_subscribers('/ping') == 1  # the middleware's: the recorder only
        assert subscriber_count(talker, '/ping') == 2
        raws = [bytes(serialize_message(Int32(data=i))) for i in range(20)]
        for raw in raws:
            pub.publish(raw)
        assert local == []  # nothing is delivered inside publish
        executor.spin_once(timeout_sec=0.0)
        assert local == raws
        for _ in range(200):
            if len(remote) == len(raws):
                break
            remote_executor.spin_once(timeout_sec=0.05)
        assert [deserialize_message(r, Int32).data for r in remote] == list(range(20))
    finally:
        remote_node.destroy_node()
        remote_executor.shutdown()
        rclpy.try_shutdown(context=other)
        talker.destroy_node()
        listener.destroy_node()
        executor.shutdown()


def test_without_delivery_a_loop_publisher_is_the_middleware_s(ctx):
    node = rclpy.create_node('plain', context=ctx)
    got = []
    sub = subscribe_loop(node, Int32, 'plain', got.append, control_loop_qos())
    assert sub is not None  # a middleware subscription
    pub = LoopPublisher(node, Int32, 'plain', control_loop_qos())
    executor = LoopExecutor(context=ctx)
    executor.add_node(node)
    pub.publish(bytes(serialize_message(Int32(data=3))))
    for _ in range(100):
        if got:
            break
        executor.spin_once(timeout_sec=0.05)
    assert [deserialize_message(r, Int32).data for r in got] == [3]
    node.destroy_node()
    executor.shutdown()


def test_a_hop_to_another_process_is_written_at_once_after_the_outbox(ctx):
    """A loop topic the process does not carry (the command to a lab's driver) is written
    at once, after what waits in the outbox, so the recorder receives the process's
    messages in the order they were published; a side topic waits for the chain's end."""
    delivery = in_process.deliver_in_process(['desired'])
    node = rclpy.create_node('container', context=ctx)
    written = []

    class Recording:
        def __init__(self, name):
            self.name = name

        def publish(self, msg):
            written.append((self.name, msg))

    publishers = {}
    for topic, side in (('desired', False), ('command', False), ('truth', True)):
        publishers[topic] = LoopPublisher(node, Int32, topic, control_loop_qos(), side=side)
        publishers[topic].publisher = Recording(topic)
    publishers['desired'].publish(b'd')
    publishers['truth'].publish(b't')
    assert written == []
    publishers['command'].publish(b'c')
    assert written == [('desired', b'd'), ('truth', b't'), ('command', b'c')]
    publishers['truth'].publish(b't2')
    delivery.serve(until=float('inf'))
    assert written[-1] == ('truth', b't2') and not delivery.pending
    node.destroy_node()
