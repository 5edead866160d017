"""ROS domain ids held with lock files: two holders never get the same id; a closed one frees it.
The graph's Fast DDS profile: UDP only, unless the environment names a profiles file."""

import xml.etree.ElementTree as ET

import pytest

from quad_fntsmc.domain import DOMAINS, PROFILES_VARS, RANGE_VAR, dds_env, lock_domain_id


def test_held_ids_are_distinct_and_freed_on_close(tmp_path):
    first, h1 = lock_domain_id(tmp_path, start=41)
    second, h2 = lock_domain_id(tmp_path, start=41)
    assert (first, second) == (DOMAINS[41], DOMAINS[42])
    h1.close()
    again, h3 = lock_domain_id(tmp_path, start=41)
    assert again == first
    h2.close()
    h3.close()


def test_all_taken_is_an_error(tmp_path):
    handles = [lock_domain_id(tmp_path)[1] for _ in DOMAINS]
    try:
        with pytest.raises(RuntimeError, match='no free ROS domain id in 1..100'):
            lock_domain_id(tmp_path)
    finally:
        for h in handles:
            h.close()


NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def _transport(path):
    """(transport type, whitelisted addresses) of the default participant profile in ``path``."""
    root = ET.parse(path).getroot()
    participant = root.find('p:participant', NS)
    assert participant.get('is_default_profile') == 'true'
    assert participant.find('p:rtps/p:useBuiltinTransports', NS).text == 'false'
    used = participant.find('p:rtps/p:userTransports/p:transport_id', NS).text
    for d in root.findall('p:transport_descriptors/p:transport_descriptor', NS):
        if d.find('p:transport_id', NS).text == used:
            return (d.find('p:type', NS).text,
                    [a.text for a in d.findall('p:interfaceWhiteList/p:address', NS)])
    raise AssertionError(f'{path}: no descriptor {used}')


@pytest.mark.parametrize('given,whitelist', [(None, []), ('SUBNET', []),
                                             ('LOCALHOST', ['127.0.0.1'])])
def test_dds_profile_is_udp_only(given, whitelist):
    env = dds_env({'OTHER': 'x'} if given is None else {'OTHER': 'x', RANGE_VAR: given})
    assert env['OTHER'] == 'x' and env[PROFILES_VARS[0]] == env[PROFILES_VARS[1]]
    assert RANGE_VAR not in env     # rmw_fastrtps would add shared memory for LOCALHOST
    assert _transport(env[PROFILES_VARS[0]]) == ('UDPv4', whitelist)


@pytest.mark.parametrize('env', [{PROFILES_VARS[0]: '/mine.xml', RANGE_VAR: 'LOCALHOST'},
                                 {PROFILES_VARS[1]: '/mine.xml'}, {RANGE_VAR: 'OFF'}])
def test_dds_env_keeps_a_users_own_profile_or_range(env):
    assert dds_env(dict(env)) == env
