"""Service types of the usv-formation graph (kept here with the messages, style.md).

``~/start`` (std_srvs/Trigger) on a plant node: start a run that waits for its graph
(publish step 0 now). The response says whether this call started it.
"""

from __future__ import annotations

from std_srvs.srv import Trigger

StartService = Trigger
"""Type of the plant's ``~/start`` service."""


def fill_start_response(response: Trigger.Response, success: bool, message: str) -> Trigger.Response:
    """Set the fields of a Trigger response and return it (for a service callback)."""
    response.success = bool(success)
    response.message = str(message)
    return response
