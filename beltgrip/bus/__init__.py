"""The bus: the Zenoh session, typed publishers and subscribers, and a node's event loop.

It sits below the nodes (`beltgrip.nodes.<type>`, shells over the logic) so that the
logic that opens a bus of its own (pipelines, trials, benches, recording tools) does not
import the node package.
"""
