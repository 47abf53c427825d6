"""``canarm commission``: find or check each joint's mapping (direction, gear, zero offset)
from the hold torques of small, slow, bounded motions under the drives' position control."""
