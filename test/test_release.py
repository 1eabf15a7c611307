"""Package hygiene: the license file matches package.xml, and the version is
the same in package.xml, setup.py and CHANGELOG.rst's newest release."""
import re
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _package_xml() -> ET.Element:
    return ET.parse(ROOT / 'package.xml').getroot()


def test_license_file_matches_package_xml():
    declared = _package_xml().findtext('license')
    assert declared == 'Apache-2.0'
    text = (ROOT / 'LICENSE').read_text(encoding='utf-8')
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text


def test_version_is_one_fact():
    version = _package_xml().findtext('version')
    setup = re.search(r"version='([^']+)'", (ROOT / 'setup.py').read_text(encoding='utf-8'))
    assert setup and setup.group(1) == version
    changelog = (ROOT / 'CHANGELOG.rst').read_text(encoding='utf-8')
    releases = re.findall(r'^(\d+\.\d+\.\d+) \(\d{4}-\d{2}-\d{2}\)\n-+$', changelog, re.M)
    assert releases and releases[0] == version, releases
    assert changelog.startswith('^^^^') and 'Changelog for package cbf_filter' in changelog
