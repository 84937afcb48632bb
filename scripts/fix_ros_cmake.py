"""Rewrite the build machine's Python paths baked into the ROS wheels' CMake exports.

The ros-jazzy-* wheels export CMake targets that name /opt/python/cp311-cp311/include/python3.11
and that Python's numpy include dir (shared/notes/ros2-from-wheels.md).  Building an interface
package fails until they point at this venv's Python and numpy.  Idempotent.
"""
from __future__ import annotations

from pathlib import Path
import re
import sys
import sysconfig

import numpy


def main() -> int:
    prefix = Path(sys.prefix)
    py_include = sysconfig.get_paths()['include']
    np_include = numpy.get_include()
    if not Path(py_include, 'Python.h').is_file():
        print(f'fix_ros_cmake: Python.h not found in {py_include}; install the Python headers',
              file=sys.stderr)
        return 1
    # The build machine's numpy include dir (site-packages/numpy/.../include).
    np_pattern = re.compile(r'/opt/python/cp311-cp311/lib/python3\.11/site-packages/numpy/'
                            r'[A-Za-z_/]*include')
    py_pattern = re.compile(r'/opt/python/cp311-cp311/include/python3\.11')
    changed = 0
    for path in (prefix / 'share').rglob('*.cmake'):
        text = path.read_text()
        if '/opt/python/' not in text:
            continue
        new = np_pattern.sub(np_include, text)
        new = py_pattern.sub(py_include, new)
        if new != text:
            path.write_text(new)
            changed += 1
    left = [p for p in (prefix / 'share').rglob('*.cmake') if '/opt/python/' in p.read_text()]
    if left:
        print(f'fix_ros_cmake: paths left unrewritten in {left[0]} (+{len(left) - 1} more)',
              file=sys.stderr)
        return 1
    print(f'fix_ros_cmake: rewrote {changed} CMake files '
          f'(python {py_include}, numpy {np_include})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
