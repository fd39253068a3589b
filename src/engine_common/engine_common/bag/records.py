"""The names of the bag's own MCAP records (one definition for the writer, the repair and the
readers)."""

LIBRARY = "engine-mpc bag writer (rosbag2 Jazzy compatible)"
CUSTOM_RECORD = "rosbag2_custom_data"
SESSION_RECORD = "engine_mpc_recording"     # {"session": ...}: which recording wrote the file
