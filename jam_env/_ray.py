"""Connecting to Ray: a local instance on loopback, or an existing cluster given as ``HOST:PORT``.

``ray.init(address=...)`` can wait a long time for a cluster that is not there, so
``connect`` first opens a TCP connection to the cluster's GCS port with a short
timeout, then waits (as briefly) for a gRPC channel to it to become ready, and
raises ``ConnectionError`` naming the address when nothing, or no gRPC server, answers.
Ray comes with the optional extra: ``pip install '.[ray]'`` in a clone.
"""

from __future__ import annotations

import os
import socket
from typing import Any

from ._extras import install_hint

#: Seconds to wait for the GCS port of ``--address`` to accept a connection.
PROBE_TIMEOUT = 3.0


def import_ray():
    try:
        import ray
    except ImportError as err:
        raise ImportError(f"Ray is an optional extra: {install_hint('ray')}") from err
    return ray


def parse_address(address: str) -> tuple[str, int]:
    """``HOST:PORT`` -> ``(host, port)``; ``ValueError`` naming the address otherwise."""
    text = address.strip()
    if text.startswith("ray://"):
        raise ValueError(f"address {address!r}: Ray Client (ray://) is not supported; give the head's GCS "
                         "HOST:PORT (the --port of `ray start --head`, default 6379)")
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"address {address!r} is not HOST:PORT (for example 127.0.0.1:6379)")
    return host, int(port)


def probe(address: str, timeout: float = PROBE_TIMEOUT) -> tuple[str, int]:
    """Open and close a TCP connection to ``address``; ``ConnectionError`` if it does not answer."""
    host, port = parse_address(address)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as err:
        raise ConnectionError(f"no Ray cluster answers at {address} ({type(err).__name__}: {err}); start one "
                              f"with `ray start --head --port {port}` or check the address") from None
    try:
        import grpc
    except ImportError:  # pragma: no cover - grpc comes with ray
        return host, port
    channel = grpc.insecure_channel(f"{host}:{port}")
    try:
        grpc.channel_ready_future(channel).result(timeout=timeout)
    except grpc.FutureTimeoutError:
        raise ConnectionError(f"{address} accepts connections but does not answer as a Ray cluster (no gRPC "
                              f"within {timeout:g} s); check the address (the head's GCS port)") from None
    finally:
        channel.close()
    return host, port


def connect(address: str | None = None, num_cpus: int | None = None, runtime_env: dict[str, Any] | None = None,
            namespace: str | None = None) -> bool:
    """Make sure this process is connected to Ray; ``True`` if this call started or joined it.

    ``address=None`` starts a local instance with ``num_cpus`` CPUs (default: all cores)
    listening on loopback only, without the dashboard; ``HOST:PORT`` joins an existing
    cluster after probing it.  An already initialised Ray is used as it is (``False``).
    """
    ray = import_ray()
    if ray.is_initialized():
        return False
    if num_cpus is not None and (isinstance(num_cpus, bool) or not isinstance(num_cpus, int) or num_cpus < 1):
        raise ValueError(f"num_cpus must be a positive integer; got {num_cpus!r}")
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if runtime_env:
        kwargs["runtime_env"] = runtime_env
    if namespace:
        kwargs["namespace"] = namespace
    if address is None:
        ray.init(num_cpus=num_cpus or os.cpu_count() or 1, _node_ip_address="127.0.0.1", **kwargs)
    else:
        probe(address)
        kwargs.pop("include_dashboard")
        ray.init(address=address.strip(), **kwargs)
    return True
