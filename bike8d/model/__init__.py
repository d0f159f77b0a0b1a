"""Encoders, adaptors, heads, the two-branch network and its builder."""

from bike8d.model.encoders import ENCODERS, ConvEncoder, Encoder, SamEncoder
from bike8d.model.network import Bike8dNet, NetworkConfig, build_network

__all__ = ["ENCODERS", "Bike8dNet", "ConvEncoder", "Encoder", "NetworkConfig", "SamEncoder", "build_network"]
