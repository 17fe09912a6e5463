"""A PtyServer's link path: claimed while it serves, removed only if it is still its own."""
import os

import pytest

from sim_driver.pty_link import LinkTaken, PtyServer


class Silent:
    def feed(self, data, now):
        pass

    def tick(self, now):
        return b""


def test_a_second_server_on_a_claimed_link_is_refused_and_touches_nothing(tmp_path):
    link = tmp_path / "pump"
    with PtyServer(Silent(), link) as first:
        target = os.readlink(link)
        with pytest.raises(LinkTaken, match=f"pid {os.getpid()}"):
            PtyServer(Silent(), tmp_path / ".." / tmp_path.name / "pump")
        assert os.readlink(link) == target and first.plugged
    assert not os.path.lexists(link)


def test_a_server_leaves_a_link_that_someone_re_pointed(tmp_path):
    link = tmp_path / "pump"
    server = PtyServer(Silent(), link).start()
    link.unlink()
    link.symlink_to(tmp_path / "elsewhere")
    server.close()
    assert os.readlink(link) == str(tmp_path / "elsewhere")


def test_a_dangling_link_of_a_dead_server_is_replaced_and_the_claim_ends_with_the_server(tmp_path):
    link = tmp_path / "pump"
    link.symlink_to("/dev/pts/no-such-pty")
    with PtyServer(Silent(), link) as server:
        assert os.readlink(link) == server._slave_path
    with PtyServer(Silent(), link):
        assert os.path.lexists(link)
