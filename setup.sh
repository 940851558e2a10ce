# Source this file (bash or zsh) from the repository root, or run `make shell`:
#     source setup.sh
# It activates the venv (.venv), sources install/setup.bash (colcon: PYTHONPATH and
# AMENT_PREFIX_PATH of the built package) and puts install/nnftsmc_ros/lib/nnftsmc_ros on
# PATH, so that every executable runs by name: `nnftsmc <verb>` (the umbrella command; use
# `nnftsmc echo`, as `echo` is the shell's builtin), the tools' aliases and the nodes
# (`arm_sim --ros-args ...`, as `ros2 run nnftsmc_ros arm_sim` would).  Build first
# (`make build`).
if [ -n "${BASH_SOURCE:-}" ]; then
    _nnftsmc_root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
else
    _nnftsmc_root="$(cd "$(dirname "$0")" && pwd)"
fi
if [ -n "${NNFTSMC_SHELL:-}" ] && [ -f "$HOME/.bashrc" ]; then
    . "$HOME/.bashrc"  # make shell: this file is the shell's rcfile
fi
if [ ! -f "$_nnftsmc_root/install/setup.bash" ]; then
    echo "setup.sh: $_nnftsmc_root/install/setup.bash not found: run 'make build' first" >&2
else
    . "$_nnftsmc_root/.venv/bin/activate"
    . "$_nnftsmc_root/install/setup.bash"
    case ":$PATH:" in
        *":$_nnftsmc_root/install/nnftsmc_ros/lib/nnftsmc_ros:"*) ;;
        *) export PATH="$_nnftsmc_root/install/nnftsmc_ros/lib/nnftsmc_ros:$PATH" ;;
    esac
fi
unset _nnftsmc_root
