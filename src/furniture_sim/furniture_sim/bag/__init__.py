"""rosbag2/MCAP bags without rclpy: crash-safe writing, recovering reading, message types, TF.

A bag is a rosbag2 directory ``<dir>/metadata.yaml`` + ``<dir>/<dirname>_0.mcap`` that
``ros2 bag``, rosbags and the mcap library all read.

- :mod:`.writer`: :class:`BagWriter`, crash-safe recording of already-serialized messages
  (after ``kill -9`` at most about ``flush_period_s`` is lost).
- :mod:`.reader`: :func:`read_bag`, also of a killed recording (every complete chunk).
- :mod:`.metadata`: ``metadata.yaml`` and the recorded QoS (:class:`TopicQos`).
- :mod:`.types`: the rosbags typestore, :func:`serialize` / :func:`deserialize`.
- :mod:`.tf`: :func:`tf_message_cdr`, a planar ``tf2_msgs/msg/TFMessage``.
"""

from .metadata import LATCHED, VOLATILE, TopicInfo, TopicQos, recorded_topics
from .reader import BagIterator, BagMessage, BagReadReport, is_finalized, read_bag
from .tf import tf_message_cdr
from .types import deserialize, serialize
from .writer import CHUNK_SIZE_BYTES, DEFAULT_FLUSH_PERIOD_S, BagWriter

__all__ = [
    "BagIterator",
    "BagMessage",
    "BagReadReport",
    "BagWriter",
    "CHUNK_SIZE_BYTES",
    "DEFAULT_FLUSH_PERIOD_S",
    "LATCHED",
    "TopicInfo",
    "TopicQos",
    "VOLATILE",
    "deserialize",
    "is_finalized",
    "read_bag",
    "recorded_topics",
    "serialize",
    "tf_message_cdr",
]
