#!/usr/bin/env python3
"""A SKETCH of a ROS 2 bridge for SALM: it has not been run. No ROS 2 installation was available where
SALM is developed, so this node was written against the rclpy, nav_msgs, geometry_msgs, people_msgs
and tf2_ros APIs as documented, and never executed; treat it as a starting point to review and test
on a robot. docs/ros2.md gives the mapping it implements, and docs/examples/ws_twist_client.py, which
is tested, does the same over the WebSocket without ROS.

What it does, once per control tick (0.25 s):
  /odom (nav_msgs/Odometry)          -> the observation's `robot` (pose in the odom frame; the twist,
                                        given in the base frame, rotated into the odom frame)
  /people (people_msgs/People)       -> the observation's `humans` (positions and velocities
                                        transformed into the odom frame; string names -> numeric ids)
  the episode's `command` frames     -> /cmd_vel (geometry_msgs/Twist, base frame), zero once the
                                        command is older than its lifetime (`valid_for_s`)
  /salm/say (std_msgs/String)        -> a `feedback` frame: what the user said

Run (on a robot, after review):  ros2 run <your package> ros2_bridge --ros-args -p url:=http://host:8080
"""

import json
import math
import threading
import time
import urllib.request

import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from people_msgs.msg import People
from rclpy.node import Node
from std_msgs.msg import String
from tf2_ros import Buffer, TransformListener
from websockets.sync.client import connect

TICK_S = 0.25
DEFAULT_VALID_FOR_S = 0.5
ROBOT_RADIUS_M = 0.3
PERSON_RADIUS_M = 0.3


def yaw_of(q):
    """The rotation about z of a geometry_msgs/Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def to_body(vx, vy, yaw):
    """A world-frame (odom) velocity in the base frame."""
    return math.cos(yaw) * vx + math.sin(yaw) * vy, -math.sin(yaw) * vx + math.cos(yaw) * vy


class SalmBridge(Node):
    def __init__(self):
        super().__init__("salm_bridge")
        self.url = self.declare_parameter("url", "http://127.0.0.1:8080").value
        self.odom_frame = self.declare_parameter("odom_frame", "odom").value
        goal = self.declare_parameter("goal", [4.0, 0.0]).value
        self.tf = Buffer()
        TransformListener(self.tf, self)
        self.odom = None
        self.people = None
        self.ids = {}  # people_msgs names (strings) -> SALM's numeric tracking ids
        self.command = None  # (twist, received at, valid for)
        self.lock = threading.Lock()
        self.cmd_vel = self.create_publisher(Twist, "/cmd_vel", 10)
        self.create_subscription(Odometry, "/odom", self.on_odom, 10)
        self.create_subscription(People, "/people", self.on_people, 10)
        self.create_subscription(String, "/salm/say", self.on_say, 10)
        body = json.dumps({"task": "p2p", "goal": {"x": goal[0], "y": goal[1]}}).encode()
        req = urllib.request.Request(f"{self.url}/v1/episodes", body, {"Content-Type": "application/json"})
        self.episode = json.load(urllib.request.urlopen(req, timeout=10))
        self.ws = connect(self.episode["ws_url"],
                          additional_headers={"Authorization": f"Bearer {self.episode['token']}"})
        threading.Thread(target=self.read_frames, daemon=True).start()
        self.create_timer(TICK_S, self.tick)
        # The watchdog runs faster than the tick, so a stale command stops the base promptly.
        self.create_timer(0.05, self.watchdog)

    def on_odom(self, msg):
        self.odom = msg

    def on_people(self, msg):
        self.people = msg

    def on_say(self, msg):
        self.ws.send(json.dumps({"type": "feedback", "text": msg.data}))

    def humans(self):
        """The tracked people in the odom frame."""
        if self.people is None:
            return []
        tf = self.tf.lookup_transform(self.odom_frame, self.people.header.frame_id, rclpy.time.Time())
        yaw = yaw_of(tf.transform.rotation)
        c, s = math.cos(yaw), math.sin(yaw)
        t = tf.transform.translation
        out = []
        for p in self.people.people:
            number = self.ids.setdefault(p.name, len(self.ids) + 1)
            out.append({"id": number,
                        "px": t.x + c * p.position.x - s * p.position.y,
                        "py": t.y + s * p.position.x + c * p.position.y,
                        "vx": c * p.velocity.x - s * p.velocity.y,
                        "vy": s * p.velocity.x + c * p.velocity.y,
                        "radius": PERSON_RADIUS_M})
        return out

    def tick(self):
        if self.odom is None:
            return
        pose, twist = self.odom.pose.pose, self.odom.twist.twist
        yaw = yaw_of(pose.orientation)
        # Odometry's twist is in the child (base) frame; SALM's robot velocity is in the odom frame.
        vx = math.cos(yaw) * twist.linear.x - math.sin(yaw) * twist.linear.y
        vy = math.sin(yaw) * twist.linear.x + math.cos(yaw) * twist.linear.y
        # SALM's clock is the episode's: seconds since its first observation (ROS time since 1970
        # is beyond the observation's range, 1e9 s).
        stamp = self.odom.header.stamp.sec + self.odom.header.stamp.nanosec * 1e-9
        self.t0 = getattr(self, "t0", stamp)
        self.ws.send(json.dumps({
            "type": "observation", "t": stamp - self.t0,
            "robot": {"px": pose.position.x, "py": pose.position.y, "vx": vx, "vy": vy, "radius": ROBOT_RADIUS_M},
            "humans": self.humans(),
        }))
        self.yaw = yaw

    def read_frames(self):
        for text in self.ws:
            frame = json.loads(text)
            if frame["type"] != "command":
                self.get_logger().info(text)
                continue
            out = Twist()
            if "linear_x" in frame:
                out.linear.x, out.linear.y, out.angular.z = frame["linear_x"], frame["linear_y"], frame["angular_z"]
            else:  # a server without the body-frame twist: rotate the world-frame velocity (holonomic base)
                out.linear.x, out.linear.y = to_body(frame["vx"], frame["vy"], getattr(self, "yaw", 0.0))
            with self.lock:
                self.command = (out, time.monotonic(), frame.get("valid_for_s", DEFAULT_VALID_FOR_S))
            self.cmd_vel.publish(out)

    def watchdog(self):
        with self.lock:
            if self.command and time.monotonic() - self.command[1] > self.command[2]:
                self.cmd_vel.publish(Twist())  # the command has expired: stop
                self.command = None


def main():
    rclpy.init()
    rclpy.spin(SalmBridge())


if __name__ == "__main__":
    main()
