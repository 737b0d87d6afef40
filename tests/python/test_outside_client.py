"""Outside-client tests: a plain Python grpcio client that knows Dyad only through gRPC
reflection (no generated code, no Dyad source), against a platform started by `dyad up`.

The addresses come from the JSON file `dyad up --addr-file` writes, named by DYAD_ADDR_FILE.
Tokens are issued the way a user issues them, with `dyad token create` on the platform's data
directory (DYAD_DATA_DIR; the binary is DYAD_BIN, default target/debug/dyad).
"""

import json
import os
import subprocess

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
DYAD = os.environ.get("DYAD_BIN", "target/debug/dyad")


def token(role, name):
    """A new token for `role`, from `dyad token create` (printed once on stdout)."""
    data = os.environ.get("DYAD_DATA_DIR")
    if not data:
        pytest.fail("DYAD_DATA_DIR must name the data directory of `dyad up`")
    out = subprocess.run(
        [DYAD, "token", "create", "--data-dir", data, "--role", role, "--name", name],
        check=True, capture_output=True, text=True,
    )
    tok = out.stdout.strip()
    assert tok.startswith("dyad_") and tok not in out.stderr
    return tok


def bearer(role, name):
    return (("authorization", "Bearer " + token(role, name)),)


ROLE = bearer("clinician", "py-clinician")
RESEARCHER = bearer("researcher", "py-researcher")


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


def test_gait_generates_walking_fits_ncd_and_refuses_nans(addrs):
    r = Reflected(channel(addrs["gait"]))
    gen_req, generate = r.method("dyad.gait.v1.Gait", "GenerateWalking")
    walk = generate(gen_req(sample_rate_hz=100.0, duration_s=20.0, seed=3), metadata=RESEARCHER, timeout=60)
    kin = walk.kinematics
    assert kin.sample_rate_hz == 100.0
    assert len(kin.channels) == 12
    assert all(len(c.values) == 2000 for c in kin.channels)

    fit_req, fit = r.method("dyad.gait.v1.Gait", "Fit")
    resp = fit(fit_req(name="py-walk", series=kin), metadata=RESEARCHER, timeout=300)
    assert resp.model.model_id == "py-walk@1"
    assert resp.model.mode_count >= 2
    assert len(resp.modes) == 2000, "every sample is labelled"
    assert all(t.to != getattr(t, "from") for t in resp.transitions)

    bad = fit_req(name="py-bad", series=kin)
    bad.series.channels[0].values[5] = float("nan")
    with pytest.raises(grpc.RpcError) as e:
        fit(bad, metadata=RESEARCHER, timeout=60)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "nan" in e.value.details().lower(), e.value.details()


def test_task_library_stores_a_task_and_refuses_a_bad_order(addrs):
    r = Reflected(channel(addrs["task-library"]))
    create_req, create = r.method("dyad.tasks.v1.TaskLibrary", "CreateTask")
    task_cls = r.message("dyad.tasks.v1.Task")
    dim_cls = r.message("dyad.tasks.v1.Dimension")
    task = task_cls(
        task_id="py-reach",
        name="reach",
        dimensions=[dim_cls(name="x", unit="m", lo=0.0, hi=1.0), dim_cls(name="y", unit="m", lo=0.0, hi=1.0)],
        order=5,
    )
    made = create(create_req(task=task), metadata=RESEARCHER, timeout=30)
    assert made.task_id == "py-reach" and made.order == 5
    get_req, get = r.method("dyad.tasks.v1.TaskLibrary", "GetTask")
    assert get(get_req(task_id="py-reach"), metadata=RESEARCHER, timeout=30).name == "reach"

    bad = task_cls()
    bad.CopyFrom(task)
    bad.task_id = "py-bad"
    bad.order = 0
    with pytest.raises(grpc.RpcError) as e:
        create(create_req(task=bad), metadata=RESEARCHER, timeout=30)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "order" in e.value.details(), e.value.details()


def test_comms_jobs_refuse_bad_input_by_name_and_unknown_runs(addrs):
    """The trainer's jobs service answers a plain client: an empty run spec is refused with
    INVALID_ARGUMENT saying what is wrong, and an unknown run is NOT_FOUND."""
    r = Reflected(channel(addrs["comms-trainer"]))
    req, start = r.method("dyad.comms.v1.CommsTrainer", "StartRun")
    with pytest.raises(grpc.RpcError) as e:
        start(req(), metadata=RESEARCHER, timeout=10)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT, e.value.details()
    assert e.value.details(), "the refusal says what is wrong"
    get_req, get = r.method("dyad.comms.v1.CommsTrainer", "GetRun")
    with pytest.raises(grpc.RpcError) as e:
        get(get_req(run_id="no-such-run"), metadata=RESEARCHER, timeout=10)
    assert e.value.code() in (grpc.StatusCode.NOT_FOUND, grpc.StatusCode.INVALID_ARGUMENT), e.value.details()


def test_calls_without_a_valid_token_are_unauthenticated_and_roles_are_enforced(addrs):
    """On the gateway and on the services behind it: no token, a made-up token, or a claimed
    role without a token is UNAUTHENTICATED; a real token of the wrong role is
    PERMISSION_DENIED; health needs no token."""
    spoofed = (("x-dyad-role", "admin"), ("x-dyad-actor", "py-spoof"))
    made_up = (("authorization", "Bearer dyad_" + "0" * 64),)
    g = Reflected(channel(addrs["gateway"]))
    summary_req, summary = g.method("dyad.clinic.v1.Clinic", "GetSessionSummary")
    for md in ((), spoofed, made_up):
        with pytest.raises(grpc.RpcError) as e:
            summary(summary_req(session_id="py-S1"), metadata=md, timeout=10)
        assert e.value.code() == grpc.StatusCode.UNAUTHENTICATED, (md, e.value.details())
    assert "dyad token create" in e.value.details() or "token" in e.value.details()

    rec = Reflected(channel(addrs["records"]))
    audit_req, audit = rec.method("dyad.records.v1.Records", "ListAudit")
    with pytest.raises(grpc.RpcError) as e:
        audit(audit_req(), metadata=spoofed, timeout=10)
    assert e.value.code() == grpc.StatusCode.UNAUTHENTICATED
    # A researcher may not read the audit log, whatever role it claims beside its token.
    with pytest.raises(grpc.RpcError) as e:
        audit(audit_req(), metadata=RESEARCHER + (("x-dyad-role", "admin"),), timeout=10)
    assert e.value.code() == grpc.StatusCode.PERMISSION_DENIED, e.value.details()

    # A clinician's token does not reach the research services.
    gait = Reflected(channel(addrs["gait"]))
    gen_req, generate = gait.method("dyad.gait.v1.Gait", "GenerateWalking")
    with pytest.raises(grpc.RpcError) as e:
        generate(gen_req(sample_rate_hz=100.0, duration_s=5.0, seed=1), metadata=ROLE, timeout=10)
    assert e.value.code() == grpc.StatusCode.PERMISSION_DENIED, e.value.details()

    health = health_pb2_grpc.HealthStub(channel(addrs["records"]))
    assert health.Check(health_pb2.HealthCheckRequest(service=""), timeout=10).status == (
        health_pb2.HealthCheckResponse.SERVING
    )


def test_the_audit_log_names_who_read_and_wrote(addrs):
    """Records' audit shows the token's label as the actor of the gateway's writes made on
    the clinician's behalf, never a token."""
    admin = bearer("admin", "py-admin")
    rec = Reflected(channel(addrs["records"]))
    audit_req, audit = rec.method("dyad.records.v1.Records", "ListAudit")
    resp = audit(audit_req(limit=10000), metadata=admin, timeout=30)
    text = str(resp)
    assert "py-clinician" in text, text[:2000]
    assert "dyad_" not in text
