"""rosbag2 record and replay of GlassLoc topics (serialized bytes, via rosbags)."""
