"""Outside-client tests: a plain Python grpcio client that knows Dyad only through gRPC
reflection (no generated code, no Dyad source), against a platform started by `dyad up`.

The addresses come from the JSON file `dyad up --addr-file` writes, named by DYAD_ADDR_FILE.
"""

import json
import os

import grpc
import pytest
from google.protobuf import descriptor_pool, message_factory
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import (
    ProtoReflectionDescriptorDatabase,
)

EXPECTED = {
    "gateway": "dyad.clinic.v1.Clinic",
    "device-sim": "dyad.device.v1.DeviceSimulator",
    "records": "dyad.records.v1.Records",
    "assessment": "dyad.assessment.v1.Assessment",
    "comms-trainer": "dyad.comms.v1.CommsTrainer",
    "task-library": "dyad.tasks.v1.TaskLibrary",
    "gait": "dyad.gait.v1.Gait",
}
ROLE = (("x-dyad-role", "clinician"), ("x-dyad-actor", "py-clinician"))


@pytest.fixture(scope="module")
def addrs():
    path = os.environ.get("DYAD_ADDR_FILE")
    if not path:
        pytest.fail("DYAD_ADDR_FILE must name the file written by `dyad up --addr-file`")
    with open(path) as f:
        return json.load(f)


def channel(addr):
    ch = grpc.insecure_channel(addr)
    grpc.channel_ready_future(ch).result(timeout=30)
    return ch


def list_services(ch, method):
    """Lists services through a reflection endpoint; v1 and v1alpha share the wire format."""
    call = ch.stream_stream(
        method,
        request_serializer=reflection_pb2.ServerReflectionRequest.SerializeToString,
        response_deserializer=reflection_pb2.ServerReflectionResponse.FromString,
    )
    req = reflection_pb2.ServerReflectionRequest(list_services="")
    (resp,) = list(call(iter([req]), timeout=10))
    return {s.name for s in resp.list_services_response.service}


@pytest.mark.parametrize("service", sorted(EXPECTED))
def test_reflection_lists_the_service_and_health_says_serving(addrs, service):
    ch = channel(addrs[service])
    for method in (
        "/grpc.reflection.v1.ServerReflection/ServerReflectionInfo",
        "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
    ):
        names = list_services(ch, method)
        assert EXPECTED[service] in names, (method, names)
        assert "grpc.health.v1.Health" in names
        if service == "assessment":
            # The study statistics are served beside QADR scoring.
            assert "dyad.assessment.v1.Statistics" in names, names
    health = health_pb2_grpc.HealthStub(ch)
    for name in ("", EXPECTED[service]):
        resp = health.Check(health_pb2.HealthCheckRequest(service=name), timeout=10)
        assert resp.status == health_pb2.HealthCheckResponse.SERVING


class Reflected:
    """Message classes and calls built from the server's own descriptors."""

    def __init__(self, ch):
        self.ch = ch
        self.pool = descriptor_pool.DescriptorPool(ProtoReflectionDescriptorDatabase(ch))

    def message(self, full_name):
        return message_factory.GetMessageClass(self.pool.FindMessageTypeByName(full_name))

    def method(self, service, name):
        m = self.pool.FindServiceByName(service).FindMethodByName(name)
        req = message_factory.GetMessageClass(m.input_type)
        resp = message_factory.GetMessageClass(m.output_type)
        path = f"/{service}/{name}"
        kind = self.ch.unary_stream if m.server_streaming else self.ch.unary_unary
        return req, kind(path, request_serializer=req.SerializeToString, response_deserializer=resp.FromString)


def test_gateway_enrols_and_runs_a_session(addrs):
    r = Reflected(channel(addrs["gateway"]))
    enrol_req, enrol = r.method("dyad.clinic.v1.Clinic", "EnrolParticipant")
    group = r.pool.FindEnumTypeByName("dyad.common.v1.Group").values_by_name["GROUP_ABLE_BODIED"].number
    resp = enrol(enrol_req(participant_id="py-P1", code="PY1", group=group, age=40), metadata=ROLE, timeout=30)
    assert resp.participant_id == "py-P1"

    run_req, run = r.method("dyad.clinic.v1.Clinic", "RunSession")
    events = list(
        run(
            run_req(session_id="py-S1", participant_id="py-P1", repetitions=1, resonances_hz=[1.0], seed=5),
            metadata=ROLE,
            timeout=120,
        )
    )
    assert events[-1].HasField("summary")
    summary = events[-1].summary
    assert summary.status == "completed"
    assert len(summary.trials) == 2  # one resonance x two arms
    stored = [e.trial_stored for e in events if e.HasField("trial_stored")]
    assert [t.trial_id for t in stored] == [t.trial_id for t in summary.trials]
    for t in summary.trials:
        assert t.resonance_hz == 1.0
        assert 0.0 <= t.energy_at_resonance <= 1.0 + 1e-9


def test_gateway_refuses_bad_input_with_clear_status(addrs):
    r = Reflected(channel(addrs["gateway"]))
    run_req, run = r.method("dyad.clinic.v1.Clinic", "RunSession")
    with pytest.raises(grpc.RpcError) as e:
        list(run(run_req(participant_id="nobody-here"), metadata=ROLE, timeout=30))
    assert e.value.code() == grpc.StatusCode.NOT_FOUND
    assert "nobody-here" in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        list(run(run_req(participant_id="py-P1", resonances_hz=[9.0]), metadata=ROLE, timeout=30))
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "resonances_hz[0] = 9" in e.value.details()


def test_unbuilt_services_say_unimplemented(addrs):
    r = Reflected(channel(addrs["gait"]))
    req, segment = r.method("dyad.gait.v1.Gait", "Segment")
    with pytest.raises(grpc.RpcError) as e:
        segment(req(), timeout=10)
    assert e.value.code() == grpc.StatusCode.UNIMPLEMENTED
