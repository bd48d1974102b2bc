"""Point the ROS wheels' CMake and ament files at this venv's Python.

The ``ros-jazzy-*`` wheels were built under ``/opt/python/cp311-cp311``; their exported CMake
targets name that prefix's Python and numpy include directories, and their ament
``parent_prefix_path`` markers name the prefix itself. ``rosidl_generate_interfaces`` then
fails to configure. This rewrites those paths to the running interpreter's own.

Run with the venv's Python: ``.venv/bin/python dimopt_ros/devtools/repair_cmake.py``.
Idempotent: a second run finds nothing to rewrite. Standard library only.
"""
import os
import sys
import sysconfig

BUILD_PREFIX = '/opt/python/cp311-cp311'


def replacements():
    """(old, new) pairs, most specific first."""
    import numpy
    ver = f'python{sys.version_info.major}.{sys.version_info.minor}'
    return [
        (f'{BUILD_PREFIX}/lib/{ver}/site-packages/numpy/_core/include', numpy.get_include()),
        (f'{BUILD_PREFIX}/include/{ver}', sysconfig.get_paths()['include']),
        (BUILD_PREFIX, sys.prefix),
    ]


def repair(prefix):
    """Rewrite the build host's paths in text files below ``prefix``; return files changed."""
    pairs = replacements()
    roots = [os.path.join(prefix, 'share'), os.path.join(prefix, 'lib', 'cmake')]
    changed = []
    for root in roots:
        for dirpath, _dirs, files in os.walk(root):
            for name in files:
                path = os.path.join(dirpath, name)
                if os.path.islink(path) or os.path.getsize(path) > 4 << 20:
                    continue
                try:
                    with open(path, encoding='utf-8') as f:
                        text = f.read()
                except (UnicodeDecodeError, OSError):
                    continue
                if BUILD_PREFIX not in text:
                    continue
                for old, new in pairs:
                    text = text.replace(old, new)
                with open(path, 'w', encoding='utf-8') as f:
                    f.write(text)
                changed.append(path)
    return changed


def main():
    changed = repair(sys.prefix)
    print(f'repair_cmake: {len(changed)} file(s) pointed at {sys.prefix}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
