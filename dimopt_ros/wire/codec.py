"""The two ways the loop's high-rate messages (candidates, torque profiles) go to and from
the wire: our CDR codec (:mod:`.cdr`, the default) or rclpy's serialisation through
message objects (``wire_codec:=rclpy``: the benchmark's ablation, and a reference). Both
give and take the same :class:`~.candidates.CandidateData` / :class:`~.profiles.ProfileData`.
"""
from __future__ import annotations

from typing import Any, Union

import numpy as np
from numpy.typing import ArrayLike
from dimopt_msgs.msg import DesignCandidate, TorqueProfile
from rclpy.serialization import deserialize_message, serialize_message

from ..core.evaluate import Material
from .candidates import (CandidateData, Want, candidate_cdr, candidate_from_msg,
                         candidate_to_msg, read_candidate)
from .cdr import CdrError
from .profiles import ProfileData, profile_cdr, profile_from_msg, profile_to_msg, read_profile

CODECS = ('cdr', 'rclpy')


class CdrCodec:
    name = 'cdr'
    read_candidate = staticmethod(read_candidate)
    read_profile = staticmethod(read_profile)
    candidate = staticmethod(candidate_cdr)
    profile = staticmethod(profile_cdr)

    @staticmethod
    def data(out: bytes) -> bytes:
        return out


class RclpyCodec:
    """Through rclpy message objects; what is published is a message, its bytes (for the
    recording) rclpy's serialisation."""

    name = 'rclpy'

    @staticmethod
    def read_candidate(data: bytes) -> CandidateData:
        try:
            return candidate_from_msg(deserialize_message(data, DesignCandidate))
        except Exception as e:          # noqa: BLE001 - whatever rclpy raises for bad bytes
            raise CdrError(f'DesignCandidate: cannot be deserialised: {e}') from None

    @staticmethod
    def read_profile(data: bytes) -> ProfileData:
        try:
            return profile_from_msg(deserialize_message(data, TorqueProfile))._replace(
                raw=bytes(data))
        except Exception as e:          # noqa: BLE001 - whatever rclpy raises for bad bytes
            raise CdrError(f'TorqueProfile: cannot be deserialised: {e}') from None

    @staticmethod
    def candidate(run_id: str, candidate_id: int, links: ArrayLike, material: Material,
                  path_id: str, path_digest: str = '', evaluator: str = '', want: Want = Want(),
                  stamp_ns: int = 0) -> Any:
        return candidate_to_msg(CandidateData(
            run_id, int(candidate_id), path_id, path_digest, evaluator,
            np.asarray(links, dtype=float), material.mass_per_length, material.radius,
            material.gravity, material.elbow, material.payload_mass,
            np.asarray(material.payload_inertia, dtype=float), want, stamp_ns))

    @staticmethod
    def profile(p: ProfileData) -> Any:
        return profile_to_msg(p)

    @staticmethod
    def data(out: Any) -> bytes:
        return serialize_message(out)


def codec(name: str) -> Union[type[CdrCodec], type[RclpyCodec]]:
    return RclpyCodec if name == 'rclpy' else CdrCodec
