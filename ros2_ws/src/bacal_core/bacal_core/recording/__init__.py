"""rosbag2 recordings (MCAP and sqlite3 storage) read, and written as MCAP, without ROS.

One job per module, as in ``rosbags.rosbag2``: ``errors`` (``BagError`` and its kinds),
``metadata`` (metadata.yaml version 9 and the QoS form), ``schema`` (message definitions and type
hashes from the installed interfaces), ``recovery`` (scanning an MCAP file whose writer died),
``storage`` (what one storage file offers the reader), ``mcap_file`` and ``sqlite3_file`` (the
two storages), ``reader`` (``Bag``), ``writer`` (``BagWriter``) and ``selection`` (what the
recorder records).
"""
