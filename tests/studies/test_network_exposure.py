"""A local Dask cluster listens on loopback only: scheduler, workers and dashboard."""

import ipaddress

import pytest

from tdcontrol.errors import ParameterError
from tdcontrol.studies import distributed as tdist

pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")


def listening_addresses():
    """The addresses this process and its children listen on (TCP)."""
    me = psutil.Process()
    found = set()
    for proc in [me, *me.children(recursive=True)]:
        try:
            conns = proc.net_connections(kind="tcp")
        except (psutil.AccessDenied, psutil.NoSuchProcess):
            continue
        found |= {c.laddr.ip for c in conns if c.status == psutil.CONN_LISTEN}
    return found


@pytest.mark.slow
def test_a_local_cluster_listens_on_loopback_only():
    before = listening_addresses()
    with tdist.connect(n_workers=1) as client:
        assert client.dashboard_link.startswith("http://127.0.0.1:")
        opened = listening_addresses() - before
    assert opened, "the cluster opened no listening socket"
    assert all(ipaddress.ip_address(ip).is_loopback for ip in opened), opened


@pytest.mark.parametrize("host", ["", "0.0.0.0:8787", "tcp://x", 5])
def test_a_malformed_host_is_refused_before_anything_starts(host):
    with pytest.raises(ParameterError, match=r"^connect\.host must be an interface address"):
        with tdist.connect(n_workers=1, host=host):
            pass
