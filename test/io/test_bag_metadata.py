"""metadata.yaml as the writers put it out: assembled from cached topic entries, it must say
exactly what one dump of the whole document says."""

import pytest
import yaml

from vgd_ros.io import bag_metadata
from vgd_ros.io.bag import QOS_LATCHED, QOS_RELIABLE, QOS_SENSOR

NAMES = ["cam00/image_raw", "/tf", "x: y", "'quoted'", "weird - [x]", "#hash", "n" * 120]


def records(count: int) -> list[bag_metadata.TopicRecord]:
    profiles = [QOS_RELIABLE, QOS_LATCHED, QOS_SENSOR]
    out = [
        bag_metadata.TopicRecord(
            name, "std_msgs/msg/String", [profiles[i % 3]], "RIHS01_" + "a" * 64, 7 * i
        )
        for i, name in enumerate(NAMES[:count])
    ]
    # A record read back from a bag carries its profiles as plain dicts.
    out.append(bag_metadata.TopicRecord("read_back", "x/msg/Y", [{"depth": 5}], "", 3))
    return out


@pytest.mark.parametrize("count", [0, 1, len(NAMES)])
def test_the_assembled_metadata_is_the_whole_documents_dump(count) -> None:
    topics = records(count)
    whole = bag_metadata._dump(
        {"rosbag2_bagfile_information": bag_metadata._information("b.mcap", topics, 5, 99)}
    )
    assembled = bag_metadata.metadata_yaml("b.mcap", topics, 5, 99)
    assert assembled == whole
    info = yaml.safe_load(assembled)["rosbag2_bagfile_information"]
    assert [t["message_count"] for t in info["topics_with_message_count"]] == [
        t.count for t in topics
    ]


def test_a_topics_new_count_is_written_not_the_cached_one() -> None:
    topics = records(2)
    bag_metadata.metadata_yaml("b.mcap", topics, 5, 99)
    topics[1].count = 12345
    info = yaml.safe_load(bag_metadata.metadata_yaml("b.mcap", topics, 5, 99))
    assert (
        info["rosbag2_bagfile_information"]["topics_with_message_count"][1]["message_count"]
        == 12345
    )
    assert info["rosbag2_bagfile_information"]["message_count"] == sum(t.count for t in topics)


def test_no_topics_is_an_empty_list() -> None:
    info = yaml.safe_load(bag_metadata.metadata_yaml("b.mcap", [], 0, 0))
    assert info["rosbag2_bagfile_information"]["topics_with_message_count"] == []
