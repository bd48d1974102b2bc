"""Check the tools a set-up needs before anything is installed; say what is missing.

Exit 1 with one line per missing tool and how to get it, instead of a CMake trace later.
Standard library only; run with the Python that will create the venv.
"""
import os
import shutil
import sys
import sysconfig

APT = 'apt-get install'


def missing_tools():
    problems = []
    if sys.version_info[:2] != (3, 11):
        problems.append(
            f'Python 3.11 is required (the ROS 2 Jazzy wheels are cp311), this is '
            f'{sys.version.split()[0]} at {sys.executable}: run make PYTHON=python3.11')
    try:
        import venv  # noqa: F401
        import ensurepip  # noqa: F401
    except ImportError:
        problems.append(f'the Python venv module is missing: {APT} python3-venv')
    include = sysconfig.get_paths()['include']
    if not os.path.exists(os.path.join(include, 'Python.h')):
        problems.append(f'Python headers (Python.h) not found in {include}: '
                        f'{APT} python3-dev')
    for names, what, pkg in ((('cmake',), 'cmake (3.16 or newer)', 'cmake'),
                             (('cc', 'gcc', 'clang'), 'a C compiler', 'build-essential'),
                             (('c++', 'g++', 'clang++'), 'a C++ compiler', 'build-essential'),
                             (('make', 'ninja'), 'a build tool (make or ninja)', 'make')):
        if not any(shutil.which(n) for n in names):
            problems.append(f'{what} not found on PATH (looked for {", ".join(names)}): '
                            f'{APT} {pkg}')
    return problems


def main():
    problems = missing_tools()
    for p in problems:
        print(f'dimopt set-up: missing: {p}', file=sys.stderr)
    return 1 if problems else 0


if __name__ == '__main__':
    sys.exit(main())
