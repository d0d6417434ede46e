"""The gateway against its own OpenAPI, with schemathesis: every check, on positive and negative
generated requests, with the operator's token, on the in-process app over a fake backend.

Among what this found: a 405 whose `Allow` named only one of a path's routes' methods, a body
that is not UTF-8 answered with an undocumented 400, 2.0 refused as a node id though JSON Schema
calls it an integer, and a NaN in a body that turned the 422 into a 500.
"""

from __future__ import annotations

from collections import Counter

import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from services.gateway.main import create_app
from tests.services.gateway.test_gateway import OPERATOR_TOKEN, TOKENS, World

CONFIG = schemathesis.Config.from_dict(
    {"auth": {"openapi": {"HTTPBearer": {"bearer": OPERATOR_TOKEN}}}})
schema = schemathesis.openapi.from_asgi("/openapi.json", create_app(World().backend, TOKENS),
                                        config=CONFIG).exclude(path="/api/v1/events")
# (the event stream never ends: tests/services/gateway/test_events.py tests it over a real socket)

#: hypothesis stops early where an operation has few distinct inputs (GET /health has none)
CASES_PER_OPERATION = 150
MIN_CASES = 1000

calls: Counter[str] = Counter()


@pytest.fixture(scope="module", autouse=True)
def enough_cases():
    """After the module: at least MIN_CASES requests, when every operation ran (not under -k)."""
    yield
    operations = {op.ok().label for op in schema.get_all_operations()}
    if set(calls) == operations:  # 1180 on the last count
        assert sum(calls.values()) >= MIN_CASES, calls


@schema.parametrize()
@settings(max_examples=CASES_PER_OPERATION, deadline=None,
          suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case) -> None:
    calls[case.operation.label] += 1
    case.call_and_validate()
