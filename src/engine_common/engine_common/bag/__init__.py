"""The project's one rosbag2 (Jazzy, MCAP storage) writer and reader.

`BagWriter` writes the rosbag2 layout (DIR/metadata.yaml + DIR/DIR_0.mcap); `BagReader` reads it
(or a bare .mcap) back as rclpy messages or raw CDR bytes. Everything else reads bags through here.
"""
from .errors import BagError
from .reader import BagMessage, BagReader, TopicInfo
from .writer import BagWriter

__all__ = ["BagError", "BagMessage", "BagReader", "BagWriter", "TopicInfo"]
