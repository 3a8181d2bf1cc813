"""Which Fast DDS profile the monitor starts with (beck_monitor/ros/dds.py), without DDS: the
node's own unless the user chose one or runs another middleware."""

from __future__ import annotations

import pytest

from beck_monitor.ros import dds

VARIABLE = dds.PROFILE_VARIABLE


@pytest.fixture(autouse=True)
def _empty_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def test_the_defaults_profile_makes_no_profile_the_default():
    text = dds.DEFAULTS.read_text()
    assert '<participant ' in text and 'is_default_profile' not in text


def test_the_profile_is_a_file_beside_the_module_with_the_documented_port():
    text = dds.PROFILE.read_text()
    assert f'<port_queue_capacity>{dds.PORT_QUEUE}</port_queue_capacity>' in text
    # Both of Fast DDS's own transports, so that discovery beyond the machine still works.
    assert '<type>SHM</type>' in text and '<type>UDPv4</type>' in text


@pytest.mark.parametrize('rmw', ['', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp'])
def test_without_a_choice_fast_dds_gets_the_nodes_profile(rmw):
    environ = {'RMW_IMPLEMENTATION': rmw} if rmw else {}
    dds.choose_profile(environ)
    assert environ[VARIABLE] == str(dds.PROFILE)
    assert f'shared-memory port of {dds.PORT_QUEUE} messages' in dds.describe(environ)


@pytest.mark.parametrize(
    'environ, said',
    [
        ({VARIABLE: '/etc/mine.xml'}, 'the Fast DDS profile /etc/mine.xml'),
        ({VARIABLE: ''}, 'Fast DDS defaults'),
        ({VARIABLE: str(dds.DEFAULTS)}, 'Fast DDS defaults (shared-memory port of 512'),
        ({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, 'middleware rmw_cyclonedds_cpp'),
        ({'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}, 'FASTDDS_BUILTIN_TRANSPORTS=UDPv4 chooses'),
    ],
)
def test_a_users_choice_is_kept_and_said(environ, said):
    before = dict(environ)
    dds.choose_profile(environ)
    assert environ == before
    assert said in dds.describe(environ)


def test_a_default_profile_file_in_the_working_directory_is_a_choice(tmp_path):
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text('<dds/>')
    environ: dict[str, str] = {}
    dds.choose_profile(environ)
    assert environ == {}
    assert 'DEFAULT_FASTRTPS_PROFILES.xml (working directory)' in dds.describe(environ)


def test_the_profile_is_chosen_once_across_the_interpreters_re_execution():
    environ: dict[str, str] = {}
    dds.choose_profile(environ)
    again = dict(environ)
    dds.choose_profile(again)  # the re-executed interpreter sees it set already
    assert again == environ
    assert f'port of {dds.PORT_QUEUE}' in dds.describe(again)


def test_fast_dds_3s_variable_is_not_a_choice_fast_dds_2_reads_and_the_log_says_so():
    environ = {'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'}
    dds.choose_profile(environ)
    assert environ[VARIABLE] == str(dds.PROFILE)
    said = dds.describe(environ)
    assert f'port of {dds.PORT_QUEUE}' in said
    assert 'FASTDDS_DEFAULT_PROFILES_FILE ignored (Fast DDS 2 reads' in said


def test_fast_dds_3s_file_in_the_working_directory_is_not_a_choice_either(tmp_path):
    (tmp_path / 'DEFAULT_FASTDDS_PROFILES.xml').write_text('<dds/>')
    environ: dict[str, str] = {}
    dds.choose_profile(environ)
    assert environ[VARIABLE] == str(dds.PROFILE)
    assert 'DEFAULT_FASTDDS_PROFILES.xml in the working directory ignored' in dds.describe(environ)


def test_a_working_directory_file_fast_dds_is_told_to_skip_is_not_a_choice(tmp_path):
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text('<dds/>')
    environ = {'SKIP_DEFAULT_XML_FILE': '1'}
    dds.choose_profile(environ)
    assert environ[VARIABLE] == str(dds.PROFILE)
    assert f'port of {dds.PORT_QUEUE}' in dds.describe(environ)


def test_the_working_directory_file_wins_over_the_variable_as_in_fast_dds(tmp_path):
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text('<dds/>')
    environ = {VARIABLE: str(dds.PROFILE)}
    assert 'DEFAULT_FASTRTPS_PROFILES.xml (working directory)' in dds.describe(environ)


def test_a_working_directory_that_cannot_be_searched_hides_its_file(tmp_path, monkeypatch):
    # As Fast DDS finds no file where it may not look; the check must not raise.
    def refused(name):
        raise PermissionError(13, 'Permission denied', str(name))

    monkeypatch.setattr(dds.os, 'stat', refused)
    environ: dict[str, str] = {}
    dds.choose_profile(environ)  # the node's own profile is then not found either
    assert environ == {}
    assert 'Fast DDS defaults' in dds.describe(environ)
