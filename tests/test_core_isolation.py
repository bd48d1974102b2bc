"""The numerical core is ROS-free: importing all of it loads no rclpy."""
from __future__ import annotations

import subprocess
import sys

CODE = '''
import sys
import dimopt_ros.core.arm, dimopt_ros.core.trajectory, dimopt_ros.core.kinematics
import dimopt_ros.core.dynamics, dimopt_ros.core.objective, dimopt_ros.core.search
import dimopt_ros.core.evaluate, dimopt_ros.core.case, dimopt_ros.core.pinocchio_backend
import dimopt_ros.core.ad
bad = sorted(m for m in sys.modules if m.split('.')[0] in
             ('rclpy', 'rosidl_runtime_py', 'dimopt_msgs', 'std_msgs'))
print(','.join(bad))
'''


def test_core_imports_no_ros():
    out = subprocess.run([sys.executable, '-c', CODE], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == ''


def test_the_check_can_fail():
    code = CODE.replace('import dimopt_ros.core.ad', 'import dimopt_ros.core.ad, rclpy')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True)
    assert 'rclpy' in out.stdout
