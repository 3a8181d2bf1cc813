"""Which Fast DDS profile the monitor starts with (beck_monitor/ros/dds.py), without DDS: the
node's own unless the user chose one or runs another middleware."""

from __future__ import annotations

import os
from pathlib import Path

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


# A working directory's profile file with a default participant profile, and one without.
PARTICIPANT = (
    '<dds><profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">'
    '<participant profile_name="mine" is_default_profile="true"><rtps/></participant>'
    '</profiles></dds>'
)
WRITER_ONLY = (
    '<profiles><data_writer profile_name="w" is_default_profile="true"><qos/></data_writer>'
    '<participant profile_name="other"><rtps/></participant></profiles>'
)


def _start(profile_file: str | None = None, **environ: str) -> tuple[dict[str, str], str]:
    """The node's choice with ``profile_file``'s text as DEFAULT_FASTRTPS_PROFILES.xml in the
    working directory (none: no such file) and ``environ``: the environment it leaves, and
    the line its log gives."""
    if profile_file is not None:
        Path(dds.PROFILE_FILE).write_text(profile_file)
    dds.choose_profile(environ)
    return environ, dds.describe(environ)


def test_a_working_directory_file_with_a_default_participant_is_the_users_choice():
    environ, said = _start(PARTICIPANT)
    # Fast DDS reads the node's profile first and the working directory's after it, whose
    # default participant profile then replaces the node's.
    assert environ[VARIABLE] == str(dds.PROFILE)
    assert 'the Fast DDS profile DEFAULT_FASTRTPS_PROFILES.xml (working directory)' in said
    assert f'port of {dds.PORT_QUEUE}' not in said


def test_a_working_directory_file_without_a_default_participant_adds_to_the_profile():
    environ, said = _start(WRITER_ONLY)
    assert environ[VARIABLE] == str(dds.PROFILE)
    assert f'port of {dds.PORT_QUEUE}' in said
    assert 'with DEFAULT_FASTRTPS_PROFILES.xml (working directory; no default participant' in said


def test_a_working_directory_file_that_is_not_xml_is_said_to_be_skipped():
    # Fast DDS skips an unreadable default file without a word.
    _, said = _start('<dds><profiles>')
    assert f'port of {dds.PORT_QUEUE}' in said
    assert 'DEFAULT_FASTRTPS_PROFILES.xml in the working directory is not XML' in said


def test_a_working_directory_file_that_cannot_be_read_is_not_a_choice(monkeypatch):
    readable = dds.os.access
    monkeypatch.setattr(
        dds.os, 'access', lambda name, mode: name != dds.PROFILE_FILE and readable(name, mode)
    )
    _, said = _start(PARTICIPANT)
    assert f'port of {dds.PORT_QUEUE}' in said
    assert 'working directory' not in said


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


@pytest.mark.parametrize('skip', ['1', '10', '1 '])
def test_a_working_directory_file_fast_dds_is_told_to_skip_is_not_a_choice(skip):
    # Fast DDS skips the file when the variable's first character is 1.
    environ, said = _start(PARTICIPANT, SKIP_DEFAULT_XML_FILE=skip)
    assert environ[VARIABLE] == str(dds.PROFILE)
    assert f'port of {dds.PORT_QUEUE}' in said and 'working directory' not in said


def test_a_skip_variable_not_beginning_with_1_leaves_the_file_read():
    _, said = _start(PARTICIPANT, SKIP_DEFAULT_XML_FILE='0')
    assert 'DEFAULT_FASTRTPS_PROFILES.xml (working directory)' in said


def test_the_working_directory_file_wins_over_the_variable_as_in_fast_dds(tmp_path):
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text(PARTICIPANT)
    environ = {VARIABLE: '/etc/mine.xml'}
    assert 'DEFAULT_FASTRTPS_PROFILES.xml (working directory)' in dds.describe(environ)
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text(WRITER_ONLY)
    assert 'the Fast DDS profile /etc/mine.xml' in dds.describe(environ)


def test_a_working_directory_that_cannot_be_searched_hides_its_file(monkeypatch):
    # As Fast DDS finds no file where it may not look; the check must not raise. The node's
    # profile, named by its whole path, is found.
    stat = dds.os.stat

    def refused(name, *args, **kwargs):
        if not os.path.isabs(name):
            raise PermissionError(13, 'Permission denied', str(name))
        return stat(name, *args, **kwargs)

    Path(dds.PROFILE_FILE).write_text(PARTICIPANT)
    monkeypatch.setattr(dds.os, 'stat', refused)
    environ, said = _start()
    assert environ[VARIABLE] == str(dds.PROFILE)
    assert f'port of {dds.PORT_QUEUE}' in said and 'working directory' not in said
