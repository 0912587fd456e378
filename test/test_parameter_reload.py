"""A running compensator node refuses parameter changes unless its run allows them; where it
allows them, it takes a new parameter file whole, or rejects it whole."""
import threading

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from rths_compensator.feedforward import ModelFeedforward
from rths_compensator.node import CompensatorNode
from rths_compensator.parameters import builtin_parameter_file, read_parameter_file
from rths_compensator.two_stage import TwoStageCompensator
from rths_msgs_py.loop_executor import LoopExecutor
from rths_msgs_py.node_support import spin_until_done
from rths_msgs_py.signals import InterfaceMotion


def write_params(path, params):
    from rths_compensator.parameters import nest
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': nest(params)}}))
    return str(path)


@pytest.mark.parametrize('executor_class', [SingleThreadedExecutor, LoopExecutor])
def test_reload_is_validated_and_rejected_whole(tmp_path, domain_id, executor_class):
    """Through the parameter services, served by rclpy's executor or by the LoopExecutor the
    node executables spin (in a thread of its own; the client spins here)."""
    ff = read_parameter_file(builtin_parameter_file('feedforward_benchmark_nominal.yaml'))
    good = write_params(tmp_path / 'good.yaml', {**ff, 'algorithm': 'two_stage',
                                                 'second_stage.actuator_1.sos':
                                                 [1.0, 0.0, 0.0, 1.0, -0.5, 0.0]})
    # valid algorithm and model, but an unstable second stage: the whole file must bounce
    bad = write_params(tmp_path / 'bad.yaml', {**ff, 'algorithm': 'two_stage',
                                               'model.actuator_1.b0': 1.0,
                                               'second_stage.actuator_1.sos':
                                               [1.0, 0.0, 0.0, 1.0, -2.5, 1.5]})
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        overrides = [Parameter(k, value=v) for k, v in
                     {**ff, 'dt': 1 / 4096, 'actuator_names': ['actuator_1'],
                      'accept_parameter_changes': True}.items()]
        node = CompensatorNode(context=ctx, parameter_overrides=overrides)
        serving = executor_class(context=ctx)
        serving.add_node(node)

        def serve():
            try:
                spin_until_done(serving, Future())
            except ExternalShutdownException:  # the end of the test
                pass

        server = threading.Thread(target=serve, daemon=True)
        server.start()
        client_node = Node('reloader', context=ctx)
        client = AsyncParameterClient(client_node, '/rths/compensator')
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(client_node)
        assert client.wait_for_services(timeout_sec=10.0)
        original = node.compensator
        assert isinstance(original, ModelFeedforward)

        future = client.load_parameter_file_atomically(bad, use_wildcard=True)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        result = future.result().result
        assert not result.successful and 'unstable' in result.reason
        assert node._pending is None and node.compensator is original
        assert node.get_parameter('model.actuator_1.b0').value == ff['model.actuator_1.b0']

        future = client.load_parameter_file_atomically(good, use_wildcard=True)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.result().result.successful
        assert node.get_parameter('algorithm').value == 'two_stage'
        assert node.compensator is original  # not mid-step: from the next step on
        node._compensate(InterfaceMotion(0, np.zeros(1), np.zeros(1), np.zeros(1)))
        assert isinstance(node.compensator, TwoStageCompensator)

        future = client.set_parameters([Parameter('dt', value=1 / 1024)])
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert not future.result().results[0].successful
    finally:
        rclpy.try_shutdown(context=ctx)
    server.join(timeout=5)
    assert not server.is_alive()
    for n in (node, client_node):
        n.destroy_node()
    executor.shutdown()
    serving.shutdown()


def test_by_default_a_running_test_refuses_parameter_changes(tmp_path, domain_id):
    """Any node of the domain may call the parameter services: unless the run configuration
    allows it, the request is refused with the reason, logged, and nothing changes."""
    from rths_bringup.config import node_parameters
    from conftest import short_config
    ff = read_parameter_file(builtin_parameter_file('feedforward_benchmark_nominal.yaml'))
    cfg = short_config('benchmark_el_centro', compensator__algorithm='feedforward',
                       compensator__parameters='feedforward_benchmark_nominal.yaml')
    params = node_parameters(cfg)['compensator']
    assert params['accept_parameter_changes'] is False
    other = write_params(tmp_path / 'other.yaml', {**ff, 'model.actuator_1.b0': 1.0e7})
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        node = CompensatorNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        client_node = Node('intruder', context=ctx)
        client = AsyncParameterClient(client_node, '/rths/compensator')
        executor = SingleThreadedExecutor(context=ctx)
        for n in (node, client_node):
            executor.add_node(n)
        assert client.wait_for_services(timeout_sec=10.0)
        original = node.compensator
        future = client.load_parameter_file_atomically(other, use_wildcard=True)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        result = future.result().result
        assert not result.successful
        assert 'compensator.accept_parameter_changes' in result.reason
        future = client.set_parameters([Parameter('accept_parameter_changes', value=True)])
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert not future.result().results[0].successful  # nor can the lock be lifted
        assert node.compensator is original and node._pending is None
        assert node.get_parameter('model.actuator_1.b0').value == ff['model.actuator_1.b0']
    finally:
        rclpy.try_shutdown(context=ctx)
    executor.shutdown()
