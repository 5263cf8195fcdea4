"""The HTTP API (docs/contract.md, "HTTP"): one router per domain, request/response models in `schemas`."""
