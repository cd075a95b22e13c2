"""The TendonDesign message carries exactly the model's design fields (plus its identity and shape).

Here and not in tentacle_interfaces' tests: the model depends on the interfaces, not the reverse."""
from tentacle_interfaces.msg import TendonDesign

from tentacle_model import FIELDS


def test_design_fields_mirror_the_model():
    fields = TendonDesign.get_fields_and_field_types()
    assert set(FIELDS) <= set(fields)
    assert set(fields) - set(FIELDS) == {"name", "digest", "num_winches", "num_joints"}
