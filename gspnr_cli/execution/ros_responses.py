"""How the ROS 2 backend's service clients wait for their responses: one rclpy ``Waitable``.

The action protocol's client side is three service clients per action server
(``send_goal``, ``get_result``, ``cancel_goal``; :mod:`gspnr_cli.execution.ros_action_client`).
rclpy's executor would wait on each client itself, at a Python cost per client and wake-up (and
run each future's callbacks as a task of its own: one more wake-up per response); with three
clients per robot that was most of the backend's CPU. Instead:

- the clients are created in a callback group the executor never waits on (:func:`never_group`);
- one :func:`responses_waitable` waits on all of them at once and resolves their futures when
  responses come, so the futures' callbacks run inline, on the ROS thread;
- :func:`request` sends a request and attaches the callback to its future.

rclpy is imported inside the functions only (``import gspnr_cli.execution.ros_responses`` works
without ROS installed).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["never_group", "request", "responses_waitable"]


def request(client, message, callback: Callable[[Any], None]) -> None:
    """``client.call_async(message)``; ``callback(future)`` on the ROS thread when answered."""
    client.call_async(message).add_done_callback(callback)


def responses_waitable(callback_group):
    """One rclpy ``Waitable`` (in ``callback_group``) that waits on the service clients
    :meth:`add`-ed to it and resolves their futures when responses come (callbacks then run
    inline, on the ROS thread). A response to a request the client no longer has pending (a
    second server's answer to the same request) is dropped. Its ``clients`` list holds
    ``(client, handle, handle pointer)`` per client; clear it before destroying the clients."""
    from rclpy.waitable import NumberOfEntities, Waitable

    class Responses(Waitable):
        def __init__(self):
            super().__init__(callback_group)
            self.clients: list = []      # (client, its handle, the handle's pointer)
            self._ready: list = []
            self._entered: list = []

        def add(self, client) -> None:
            self.clients.append((client, client.handle, client.handle.pointer))

        def __enter__(self):
            self._entered = list(self.clients)
            for _, h, _ in self._entered:
                h.__enter__()

        def __exit__(self, t, v, tb):
            for _, h, _ in self._entered:
                h.__exit__(t, v, tb)
            self._entered = []

        def get_num_entities(self):
            return NumberOfEntities(num_clients=len(self._entered))

        def add_to_wait_set(self, wait_set):
            for _, h, _ in self._entered:
                wait_set.add_client(h)

        def is_ready(self, wait_set):
            ready = wait_set.get_ready_entities("client")
            if not ready:
                return False
            ready = set(ready)
            self._ready = [(c, h) for c, h, p in self._entered if p in ready]
            return bool(self._ready)

        def take_data(self):
            taken = []
            for c, h in self._ready:
                with h:
                    header, response = h.take_response(c.srv_type.Response)
                if header is not None:
                    taken.append((c, header.request_id.sequence_number, response))
            self._ready = []
            return taken

        async def execute(self, taken):
            for client, sequence, response in taken:
                try:
                    future = client.get_pending_request(sequence)
                except KeyError:       # a second server's answer to the same request
                    continue
                future.set_result(response)

    return Responses()


def never_group():
    """A callback group whose entities rclpy's executor never waits on (the service clients
    :func:`responses_waitable` waits on instead)."""
    from rclpy.callback_groups import CallbackGroup

    class Never(CallbackGroup):
        def can_execute(self, entity):
            return False

        def beginning_execution(self, entity):
            return False

        def ending_execution(self, entity):
            pass

    return Never()
