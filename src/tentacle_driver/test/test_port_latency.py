"""The U2D2's latency timer read from sysfs, and the tension cap's Goal Current rule."""
import os
import pty

import pytest

from tentacle_driver import config as driver_config
from tentacle_driver.transport import check_latency_timer, latency_timer_file, read_latency_timer_ms

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


@pytest.fixture
def usb_serial(tmp_path):
    """A /dev with ttyUSB0 and the udev rule's /dev/u2d2 link, and a /sys with its latency timer."""
    dev, sysfs = tmp_path / "dev", tmp_path / "sys"
    (dev / "serial" / "by-id").mkdir(parents=True)
    (dev / "ttyUSB0").touch()
    os.symlink(dev / "ttyUSB0", dev / "u2d2")
    os.symlink("../../ttyUSB0", dev / "serial" / "by-id" / "usb-FTDI_USB__-__Serial_Converter_FT4TFSV0-if00-port0")
    timer = sysfs / "bus" / "usb-serial" / "devices" / "ttyUSB0" / "latency_timer"
    timer.parent.mkdir(parents=True)
    timer.write_text("16\n")  # the kernel's default for an FTDI adapter
    return dev, sysfs, timer


def test_the_latency_timer_is_found_through_every_name_of_the_port(usb_serial):
    dev, sysfs, timer = usb_serial
    for name in ("ttyUSB0", "u2d2", "serial/by-id/usb-FTDI_USB__-__Serial_Converter_FT4TFSV0-if00-port0"):
        assert latency_timer_file(str(dev / name), str(sysfs)) == timer
        assert read_latency_timer_ms(str(dev / name), str(sysfs)) == 16


def test_the_kernel_default_is_refused_for_a_100_hz_cycle_naming_the_fix(usb_serial):
    dev, sysfs, timer = usb_serial
    with pytest.raises(ValueError) as err:
        check_latency_timer(str(dev / "u2d2"), 16, 0.01, str(sysfs))
    text = str(err.value)
    assert "latency timer is 16 ms" in text and "may wait 34 ms, longer than the 10 ms control cycle" in text
    assert "config/udev/99-tentamorph-u2d2.rules" in text and f"echo 1 | sudo tee {timer}" in text
    timer.write_text("1\n")  # what the udev rule sets
    assert read_latency_timer_ms(str(dev / "u2d2"), str(sysfs)) == 1
    check_latency_timer(str(dev / "u2d2"), 1, 0.01, str(sysfs))  # 4 ms fits a 10 ms cycle


def test_a_pseudo_terminal_has_no_latency_timer():
    master, slave = pty.openpty()
    try:
        assert read_latency_timer_ms(os.ttyname(slave)) is None
    finally:
        os.close(master)
        os.close(slave)


def test_the_udev_rule_names_the_u2d2_link_the_group_and_a_1_ms_latency_timer():
    rule = open(os.path.join(REPO, "config", "udev", "99-tentamorph-u2d2.rules")).read()
    lines = [line for line in rule.splitlines() if line and not line.startswith("#")]
    assert any('SYMLINK+="u2d2"' in line and 'GROUP="dialout"' in line and 'ATTRS{idVendor}=="0403"' in line
               for line in lines), rule
    assert any('ATTR{latency_timer}="1"' in line and 'DRIVERS=="ftdi_sio"' in line for line in lines), rule


def test_goal_current_caps_the_tension_and_must_sit_between_the_software_rule_and_the_limit():
    cfg = driver_config.load(os.path.join(REPO, "config", "driver", "xm430_rig.yaml"))
    # 250 N on a 10 mm drum is 2.5 N m; the XM430-W350's 4.1 N m / 2.3 A gives 1.402 A
    assert driver_config.goal_current_a(cfg, 0.01) == pytest.approx(250 * 0.01 / (4.1 / 2.3))
    with pytest.raises(driver_config.ConfigError, match=r"tension_limit_n: 250 N on a 20 mm winch needs a Goal "
                                                        r"Current of 2.805 A; the rule is overload_current_a"):
        driver_config.goal_current_a(cfg, 0.02)  # above current_limit_a (2 A)
    low = driver_config.dataclasses.replace(cfg, tension_limit=100.0)
    with pytest.raises(driver_config.ConfigError, match=r"overload_current_a \(1.2 A\) <= it"):
        driver_config.goal_current_a(low, 0.01)  # 0.56 A: the software rule would never act
