#!/usr/bin/python3
"""A simulated TurtleBot3 for vigil-ros's tests, as a rospy node (run it with /usr/bin/python3,
where Debian's rospy lives).

    turtlebot_sim.py SCENE.json LOG.jsonl

Every 1/rate seconds it integrates the last /cmd_vel it received over the time since the last
tick (exact unicycle arc), then publishes the odometry of the new pose on /odom and a 360-beam
LDS-01 scan of the scene from that pose on /scan, both with the same header stamp. A beam that
hits nothing within 3.5 m, or something closer than 0.12 m, reads 0 (as the LDS-01 driver
reports no return). It publishes the scene's goal on /move_base_simple/goal every half second
(the same stamp each time: one goal). SIGUSR1 stops the scans (the odometry goes on); SIGTERM
ends it.

The scene (JSON): {"half_width", "half_height": the walled arena [-hw, hw] x [-hh, hh];
"boxes": [[x0, y0, x1, y1], ...]; "start": [x, y, yaw]; "goal": [x, y]; "rate": Hz}.

LOG gets one JSON object per line: {"ready": true} once everything is advertised and
subscribed; {"cmd": [v, w], "t": ...} for every /cmd_vel received, in order; {"tick": n,
"stamp": [secs, nsecs], "pose": [x, y, yaw], "scan": bool} for every tick.
"""

import json
import math
import signal
import struct
import sys
import threading

import rospy
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import LaserScan

BEAMS = 360
RANGE_MIN, RANGE_MAX = 0.12, 3.5
RADIUS = 0.105  # TurtleBot3 Burger


def ray_cast(scene, px, py, dx, dy):
    """Distance from (px, py) along the unit direction (dx, dy) to the walls or a box (a box
    containing the origin is not seen)."""
    hw, hh = scene["half_width"], scene["half_height"]
    t = math.inf
    if dx > 0:
        t = min(t, (hw - px) / dx)
    elif dx < 0:
        t = min(t, (-hw - px) / dx)
    if dy > 0:
        t = min(t, (hh - py) / dy)
    elif dy < 0:
        t = min(t, (-hh - py) / dy)
    t = max(t, 0.0)
    for x0, y0, x1, y1 in scene["boxes"]:
        if x0 <= px <= x1 and y0 <= py <= y1:
            continue
        lo, hi = -math.inf, math.inf
        for p, d, a, b in ((px, dx, x0, x1), (py, dy, y0, y1)):
            if d == 0:
                if not a <= p <= b:
                    lo, hi = math.inf, -math.inf
                continue
            t1, t2 = (a - p) / d, (b - p) / d
            lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
        if lo <= hi and lo >= 0:
            t = min(t, lo)
    return t


def main():
    scene = json.load(open(sys.argv[1]))
    log = open(sys.argv[2], "w", buffering=1)
    lock = threading.Lock()
    state = {"cmd": (0.0, 0.0), "scan": True}
    x, y, theta = scene["start"]

    def write(obj):
        with lock:
            log.write(json.dumps(obj) + "\n")

    def on_cmd(msg):
        with lock:
            state["cmd"] = (msg.linear.x, msg.angular.z)
        write({"cmd": [msg.linear.x, msg.angular.z], "t": rospy.get_time()})

    def stop_scans(signum, frame):
        state["scan"] = False

    rospy.init_node("turtlebot_sim", disable_signals=True)
    signal.signal(signal.SIGUSR1, stop_scans)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda s, f: stop.set())
    scan_pub = rospy.Publisher("/scan", LaserScan, queue_size=10)
    odom_pub = rospy.Publisher("/odom", Odometry, queue_size=10)
    goal_pub = rospy.Publisher("/move_base_simple/goal", PoseStamped, queue_size=10)
    rospy.Subscriber("/cmd_vel", Twist, on_cmd, queue_size=None)

    goal = PoseStamped()
    goal.header.frame_id = "odom"
    goal.header.stamp = rospy.Time(1, 0)
    goal.pose.position.x, goal.pose.position.y = scene["goal"]
    goal.pose.orientation.w = 1.0
    write({"ready": True})

    inc = 2 * math.pi / BEAMS
    # The angles as the message carries them (float32), so that beam i is cast exactly where
    # the receiver computes it to point.
    inc32 = struct.unpack("f", struct.pack("f", inc))[0]
    period = 1.0 / scene["rate"]
    last = rospy.get_time()
    next_goal = last
    tick = 0
    while not stop.is_set():
        now = rospy.get_time()
        dt = now - last
        last = now
        with lock:
            v, w = state["cmd"]
        half = 0.5 * w * dt
        sinc = 1.0 - half * half / 6.0 if abs(half) < 1e-6 else math.sin(half) / half
        chord = v * dt * sinc
        nx = x + chord * math.cos(theta + half)
        ny = y + chord * math.sin(theta + half)
        # The walls refuse a move into them (the heading still turns), as in vigil-env.
        if abs(nx) + RADIUS <= scene["half_width"] and abs(ny) + RADIUS <= scene["half_height"]:
            x, y = nx, ny
        theta = math.atan2(math.sin(theta + w * dt), math.cos(theta + w * dt))

        stamp = rospy.Time.from_sec(now)
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = "odom"
        odom.child_frame_id = "base_footprint"
        odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
        odom.pose.pose.orientation.z = math.sin(theta / 2)
        odom.pose.pose.orientation.w = math.cos(theta / 2)
        odom.twist.twist.linear.x, odom.twist.twist.angular.z = v, w
        odom_pub.publish(odom)
        scanning = state["scan"]
        if scanning:
            scan = LaserScan()
            scan.header.stamp = stamp
            scan.header.frame_id = "base_scan"
            scan.angle_min = 0.0
            scan.angle_max = inc32 * (BEAMS - 1)
            scan.angle_increment = inc32
            scan.scan_time = period
            scan.range_min, scan.range_max = RANGE_MIN, RANGE_MAX
            ranges = []
            for i in range(BEAMS):
                a = theta + i * inc32
                r = ray_cast(scene, x, y, math.cos(a), math.sin(a))
                ranges.append(r if RANGE_MIN <= r <= RANGE_MAX else 0.0)
            scan.ranges = ranges
            scan_pub.publish(scan)
        write({"tick": tick, "stamp": [stamp.secs, stamp.nsecs], "pose": [x, y, theta],
               "scan": scanning})
        if now >= next_goal:
            goal_pub.publish(goal)
            next_goal = now + 0.5
        tick += 1
        stop.wait(max(0.0, period - (rospy.get_time() - now)))
    rospy.signal_shutdown("SIGTERM")


if __name__ == "__main__":
    main()
