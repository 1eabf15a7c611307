"""config/fastdds_local.xml and who gets it (core.paths.local_discovery_profile), and the
discovery benchmark's probe (tools/bench/discovery.py) in a real listener and mock_arm."""
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from cbf_filter.core.paths import FASTDDS_PROFILE_VARIABLES, local_discovery_profile

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def test_the_profile_is_the_default_participant_and_announces_every_quarter_second():
    (var, path), = local_discovery_profile({}).items()
    assert var == 'FASTRTPS_DEFAULT_PROFILES_FILE' and Path(path).is_file()
    part = ET.parse(path).getroot().find(f'{NS}profiles/{NS}participant')
    assert part.get('is_default_profile') == 'true'
    lease = part.find(f'{NS}rtps/{NS}builtin/{NS}discovery_config/{NS}leaseAnnouncement')
    assert (lease.find(f'{NS}sec').text, lease.find(f'{NS}nanosec').text) == ('0', '250000000')
    # The lease itself stays Fast DDS's default (a dead participant dropped as late as before).
    assert part.find(f'{NS}rtps/{NS}builtin/{NS}discovery_config/{NS}leaseDuration') is None


@pytest.mark.parametrize('var', FASTDDS_PROFILE_VARIABLES)
def test_a_profile_the_user_named_wins(var):
    assert local_discovery_profile({var: '/etc/my_profile.xml'}) == {}
    assert local_discovery_profile({var: ''}) != {}


@pytest.mark.ros
def test_the_discovery_probe_hears_the_arm():
    from cbf_filter.tools.bench.discovery import wait_once
    wait = wait_once(True)
    assert math.isfinite(wait) and -0.1 < wait < 30.0
