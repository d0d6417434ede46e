"""Navigation goals, in one place for every service (issue #22): the goal and its state
machine (`model`), their SQLite store (`store`, `statefile`, `records`), Idempotency-Keys
(`idempotency`) and their wire form (`wire`). The controller runs them; the gateway and the
viz service read them."""
