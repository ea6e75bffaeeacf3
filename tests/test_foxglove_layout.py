"""The Foxglove layout in docs/foxglove: every panel configured, every topic one of the graph's."""

import json
from pathlib import Path
import re

from bacal_core.run import topics

LAYOUT = Path(__file__).resolve().parents[1] / 'docs' / 'foxglove' / 'bacal-layout.json'
#: Every topic the graph publishes, by its name in bacal_core.run.topics (and the nodes' log).
GRAPH_TOPICS = {v for k, v in vars(topics).items() if k.isupper() and v.startswith('/')
                and v != topics.NAMESPACE} | {'/rosout'}


def panels(tree):
    if isinstance(tree, str):
        return [tree]
    return panels(tree['first']) + panels(tree['second'])


def test_every_panel_of_the_layout_is_configured_and_every_topic_exists():
    layout = json.loads(LAYOUT.read_text())
    shown = panels(layout['layout'])
    assert sorted(shown) == sorted(layout['configById'])
    named = set(re.findall(r'"(/[a-z_/]+)', json.dumps(layout['configById'])))
    assert named <= GRAPH_TOPICS, named - GRAPH_TOPICS
    used = {re.sub(r'\.[^/]*$', '', path) for path in named}
    for needed in (topics.STAND_VIEW, topics.ANGLE, topics.SPECIFIC_FORCE, topics.RESIDUALS_X,
                   topics.ESTIMATE_PARAMETERS, topics.DIAGNOSTICS, topics.STATUS):
        assert needed in used, needed
