"""ROS 2 messages of a fixed shape packed as CDR bytes directly: the bag's per-step topics, at a tenth of the cost.

A message whose strings and sequence lengths never change (its frame ids, its joint names) has one layout: every
field's offset, alignment padding included, is known once. `Layout` lays the fields out as a ROS 2 serializer
does (XCDR1, little-endian: each primitive aligned to its own size from the start of the payload, after the
4-byte encapsulation header; a string as its uint32 length with the terminating NUL, its bytes and the NUL; a
sequence as its uint32 count and its elements), folds the constant parts into bytes, and packs the rest with one
`struct.Struct` per run of variable fields. The tests hold each packer to the bytes rosbags' serializer gives.
"""

import struct
from collections.abc import Sequence

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little-endian, no options

_SIZES = {"i": 4, "I": 4, "d": 8, "B": 1}


class Layout:
    """A fixed-shape message's fields in order: constants (strings, counts) and variables (numbers)."""

    def __init__(self) -> None:
        self.offset = 0  # from the start of the payload, after the encapsulation header
        self.parts: list[bytes | str] = []  # constant bytes, or a struct format of variables
        self.count = 0  # variables so far

    def _pad(self, size: int) -> None:
        padding = -self.offset % size
        if padding:
            self._constant(bytes(padding))

    def _constant(self, data: bytes) -> None:
        if self.parts and isinstance(self.parts[-1], bytes):
            self.parts[-1] += data
        else:
            self.parts.append(data)
        self.offset += len(data)

    def numbers(self, code: str, n: int = 1) -> "Layout":
        """n variables of one struct code ("i" int32, "I" uint32, "d" float64, "B" uint8)."""
        size = _SIZES[code]
        self._pad(size)
        if self.parts and isinstance(self.parts[-1], str):
            self.parts[-1] += code * n
        else:
            self.parts.append(code * n)
        self.offset += size * n
        self.count += n
        return self

    def uint32(self, value: int) -> "Layout":
        """A constant uint32 (a sequence's count)."""
        self._pad(4)
        self._constant(struct.pack("<I", value))
        return self

    def uint8(self, value: int) -> "Layout":
        """A constant uint8 (a flag)."""
        self._constant(bytes([value]))
        return self

    def string(self, text: str) -> "Layout":
        data = text.encode() + b"\0"
        self.uint32(len(data))
        self._constant(data)
        return self

    def stamp(self) -> "Layout":
        """builtin_interfaces/Time: sec (int32), nanosec (uint32)."""
        return self.numbers("i").numbers("I")

    def header(self, frame: str) -> "Layout":
        """std_msgs/Header with a fixed frame id."""
        return self.stamp().string(frame)

    def packer(self) -> "Packer":
        return Packer(self.parts, self.count)


class Packer:
    """Packs a Layout's variables, in order, into the whole message's bytes (encapsulation header included)."""

    def __init__(self, parts: Sequence[bytes | str], count: int) -> None:
        self.pieces: list[tuple[bytes | struct.Struct, int]] = []
        for part in parts:
            if isinstance(part, bytes):
                self.pieces.append((part, 0))
            else:
                self.pieces.append((struct.Struct("<" + part), len(part)))
        self.count = count

    def pack(self, values: Sequence[float]) -> bytes:
        if len(values) != self.count:
            raise ValueError(f"the layout takes {self.count} values, not {len(values)}")
        out, at = [ENCAPSULATION], 0
        for piece, n in self.pieces:
            if n:
                out.append(piece.pack(*values[at : at + n]))
                at += n
            else:
                out.append(piece)
        return b"".join(out)


def clock() -> Packer:
    """rosgraph_msgs/Clock: (sec, nanosec)."""
    return Layout().stamp().packer()


def transforms(parent_child: Sequence[tuple[str, str]]) -> Packer:
    """tf2_msgs/TFMessage of these (parent, child) frames: per transform sec, nanosec, translation (3), rotation
    (x, y, z, w)."""
    layout = Layout().uint32(len(parent_child))
    for parent, child in parent_child:
        layout.header(parent).string(child).numbers("d", 7)
    return layout.packer()


def odometry(frame: str, child: str) -> Packer:
    """nav_msgs/Odometry: sec, nanosec, position (3), orientation (4), pose covariance (36), linear (3), angular (3),
    twist covariance (36)."""
    return Layout().header(frame).string(child).numbers("d", 7 + 36 + 6 + 36).packer()


def twist_stamped(frame: str) -> Packer:
    """geometry_msgs/TwistStamped: sec, nanosec, linear (3), angular (3)."""
    return Layout().header(frame).numbers("d", 6).packer()


def joint_state(names: Sequence[str]) -> Packer:
    """sensor_msgs/JointState of these joints, no frame: sec, nanosec, positions, velocities, efforts (n each)."""
    layout = Layout().header("").uint32(len(names))
    for name in names:
        layout.string(name)
    for _ in range(3):
        layout.uint32(len(names)).numbers("d", len(names))
    return layout.packer()


def image_head(frame: str, height: int, width: int, encoding: str, channels: int) -> Packer:
    """sensor_msgs/Image up to its pixels (sec, nanosec): the whole message is these bytes and the pixels' own,
    row by row (a uint8 sequence needs no alignment; its count is the head's last field)."""
    layout = Layout().header(frame).uint32(height).uint32(width).string(encoding)
    layout.uint8(0)  # is_bigendian
    return layout.uint32(width * channels).uint32(height * width * channels).packer()  # step, the data's count
