"""The compose test's client: a clinic session through the stack's gateway, over gRPC with
reflection (no generated code), with the admin token read from the data volume.

  compose_session.py run SESSION_ID    enrol a participant and run a short session
  compose_session.py check SESSION_ID  the stored session is complete, every trial once
  compose_session.py start SESSION_ID  start a longer session in the gateway and return
  compose_session.py wait SESSION_ID   wait until it has finished (across gateway restarts),
                                       then check that every planned trial is stored once

Environment: DYAD_TEST_GATEWAY (host:port), DYAD_TEST_TOKEN.
"""

import os
import sys
import time

import grpc
from google.protobuf import descriptor_pool, message_factory
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import (
    ProtoReflectionDescriptorDatabase,
)

CLINIC = "dyad.clinic.v1.Clinic"


def main():
    what, session_id = sys.argv[1], sys.argv[2]
    ch = grpc.insecure_channel(os.environ["DYAD_TEST_GATEWAY"])
    grpc.channel_ready_future(ch).result(timeout=30)
    md = (("authorization", "Bearer " + os.environ["DYAD_TEST_TOKEN"]),)
    pool = descriptor_pool.DescriptorPool(ProtoReflectionDescriptorDatabase(ch))

    def method(name):
        m = pool.FindServiceByName(CLINIC).FindMethodByName(name)
        req = message_factory.GetMessageClass(m.input_type)
        resp = message_factory.GetMessageClass(m.output_type)
        kind = ch.unary_stream if m.server_streaming else ch.unary_unary
        return req, kind(f"/{CLINIC}/{name}", request_serializer=req.SerializeToString,
                         response_deserializer=resp.FromString)

    if what == "run":
        group = pool.FindEnumTypeByName("dyad.common.v1.Group").values_by_name["GROUP_ABLE_BODIED"].number
        enrol_req, enrol = method("EnrolParticipant")
        enrol(enrol_req(participant_id="compose-P1", code="CP1", group=group, age=40), metadata=md, timeout=60)
        run_req, run = method("RunSession")
        events = list(run(run_req(session_id=session_id, participant_id="compose-P1", repetitions=1,
                                  resonances_hz=[1.0], seed=7), metadata=md, timeout=300))
        summary = events[-1].summary
        assert summary.status == "completed", summary
        assert len(summary.trials) == 2, summary
        print(f"   session {session_id}: {summary.status}, {len(summary.trials)} trials")
    elif what == "check":
        req, get = method("GetSessionSummary")
        s = get(req(session_id=session_id), metadata=md, timeout=60)
        ids = [t.trial_id for t in s.trials]
        assert s.status == "completed" and len(ids) == 2 and len(set(ids)) == 2, s
        print(f"   session {session_id} still stored: {s.status}, {len(ids)} trials, each once")
    elif what == "start":
        req, start = method("StartSession")
        s = start(req(session_id=session_id, participant_id="compose-P1", repetitions=3, seed=8),
                  metadata=md, timeout=60)
        print(f"   session {session_id} started: {s.planned} trials planned, state {s.state}")
    elif what == "progress":
        req, get = method("GetSessionSummary")
        s = get(req(session_id=session_id), metadata=md, timeout=60)
        print(s.stored)
    elif what == "wait":
        req, get = method("GetSessionSummary")
        deadline = time.monotonic() + 600
        while True:
            try:
                s = get(req(session_id=session_id), metadata=md, timeout=30)
                if s.state in ("finished", "aborted", "paused"):
                    break
            except grpc.RpcError as e:  # the gateway may still be coming back
                if e.code() not in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED):
                    raise
            if time.monotonic() > deadline:
                sys.exit(f"session {session_id} did not finish in 600 s")
            time.sleep(1)
        ids = [t.trial_id for t in s.trials]
        assert s.state == "finished" and s.status == "completed", s
        assert len(ids) == s.planned == s.stored and len(set(ids)) == len(ids), s
        print(f"   session {session_id}: {s.state}, {len(ids)} of {s.planned} planned trials, each once")
    else:
        sys.exit(f"unknown command {what!r}")


if __name__ == "__main__":
    main()
