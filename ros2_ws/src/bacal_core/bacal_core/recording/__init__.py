"""rosbag2 recordings (MCAP storage) read and written without ROS.

One job per module, as in ``rosbags.rosbag2``: ``errors`` (``BagError`` and its kinds),
``metadata`` (metadata.yaml version 9 and the QoS form), ``schema`` (message definitions and type
hashes from the installed interfaces), ``recovery`` (scanning a file whose writer died),
``reader`` (``Bag``) and ``writer`` (``BagWriter``).
"""
