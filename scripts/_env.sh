# shellcheck shell=bash
# Environment for the project's scripts; source it, do not run it:
#
#     source scripts/_env.sh
#
# - Keeps ROS 2 traffic on this host: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
#   RMW_IMPLEMENTATION=rmw_fastrtps_cpp.
# - Sets ROS_DOMAIN_ID only if it is unset or empty, to a value in 1..100
#   derived from the shell's pid, so that concurrent runs do not talk to each other.
# - Creates or refreshes <repo>/.venv from scripts/requirements*.txt (with uv,
#   itself installed from PyPI into the venv; pip where uv cannot be had),
#   installs both Python packages editable (no deps) and builds the interface
#   packages (src/furniture_msgs, and the tf2_msgs stand-in where none is
#   importable) with colcon into the venv (scripts/build_interfaces.py) while the
#   control-law kernels compile into their cache. A stamp file in .venv holds a hash
#   of the inputs; while it matches, nothing is installed and nothing is printed.
#   `rm -rf .venv` forces a clean rebuild. FURNITURE_PYTHON picks the base
#   interpreter (default: python3).
# - Activates the venv (VIRTUAL_ENV, PATH) and makes it the ament prefix
#   (AMENT_PREFIX_PATH, for the interface packages and installed share/ dirs).
#
# Safe under `set -euo pipefail` and from any working directory. On failure it
# returns non-zero (which stops a `set -e` caller).

_furniture_env_main() {
    local repo_root venv stamp want have py
    repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)" || return 1
    venv="$repo_root/.venv"
    stamp="$venv/.furniture_env_stamp"

    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
    if [ -z "${ROS_DOMAIN_ID:-}" ]; then
        export ROS_DOMAIN_ID=$(( $$ % 100 + 1 ))
    fi
    export FURNITURE_REPO_ROOT="$repo_root"

    want="$(_furniture_env_hash "$repo_root")" || return 1
    have=""
    if [ -r "$stamp" ] && [ -x "$venv/bin/python" ]; then
        have="$(cat "$stamp")"
    fi
    if [ "$want" != "$have" ]; then
        # Serialise concurrent first runs; the loser re-checks the stamp.
        mkdir -p "$venv" || return 1
        if command -v flock >/dev/null 2>&1; then
            (
                flock -w 900 9 || { echo "_env.sh: timed out waiting for $venv/.furniture_env.lock" >&2; exit 1; }
                if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
                    _furniture_env_install "$repo_root" "$venv" "$stamp" "$want"
                fi
            ) 9>"$venv/.furniture_env.lock" || return 1
        else
            _furniture_env_install "$repo_root" "$venv" "$stamp" "$want" || return 1
        fi
    fi

    if [ "${VIRTUAL_ENV:-}" != "$venv" ] || [ "${PATH%%:*}" != "$venv/bin" ]; then
        export VIRTUAL_ENV="$venv"
        export PATH="$venv/bin:${PATH:-}"
    fi
    case ":${AMENT_PREFIX_PATH:-}:" in
        *":$venv:"*) ;;
        *) export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
    esac
    unset PYTHONHOME
    hash -r 2>/dev/null || true
    return 0
}

# Hash of everything that decides the venv's contents.
_furniture_env_hash() (
    set -o pipefail
    cd "$1" || exit 1
    {
        for f in scripts/_env.sh scripts/requirements.txt scripts/requirements-nodeps.txt \
                 scripts/build_interfaces.py \
                 src/furniture_dsm/setup.py src/furniture_dsm/setup.cfg src/furniture_dsm/package.xml \
                 src/furniture_sim/setup.py src/furniture_sim/setup.cfg src/furniture_sim/package.xml \
                 $(find src/furniture_msgs src/stand_in -type f | LC_ALL=C sort); do
            printf '%s\n' "$f"
            cat "$f" || exit 1
        done
        "${FURNITURE_PYTHON:-python3}" -c 'import sys; print(sys.version)' || exit 1
    } | sha256sum | cut -d' ' -f1
)

# pip with its output kept back unless something other than the
# "Location ... is ignored" warnings (from this machine's pip.conf) remains.
_furniture_env_pip() {
    local venv="$1" log rc=0
    shift
    log="$(mktemp)" || return 1
    "$venv/bin/python" -m pip "$@" >"$log" 2>&1 || rc=$?
    grep -v -e "is ignored: it is neither a file nor a directory" "$log" >&2 || true
    rm -f "$log"
    return "$rc"
}

# The installer: uv (one wheel from PyPI, bootstrapped into the venv by pip, about 3 s) installs the
# requirements in about 17 s where pip took 150-200 s (pip's resolver and its bytecode pass over
# numpy, scipy and matplotlib); pip does it where uv cannot be had (FURNITURE_INSTALLER=pip forces it).
UV_VERSION=0.13.15
_furniture_env_installer() {
    local venv="$1"
    if [ "${FURNITURE_INSTALLER:-uv}" = "uv" ]; then
        if [ -x "$venv/bin/uv" ] || _furniture_env_pip "$venv" install -q "uv==$UV_VERSION"; then
            echo uv
            return 0
        fi
        echo "_env.sh: uv $UV_VERSION could not be installed: installing with pip (slower)" >&2
    fi
    echo pip
}

_furniture_env_packages() {
    local venv="$1" installer="$2"
    shift 2
    if [ "$installer" = uv ]; then
        "$venv/bin/uv" pip install -q --python "$venv/bin/python" "$@"
    else
        _furniture_env_pip "$venv" install -q "$@"
    fi
}

_furniture_env_install() {
    local repo_root="$1" venv="$2" stamp="$3" want="$4" t0=$SECONDS installer kernels rc=0
    rm -f "$stamp"
    if ! "$venv/bin/python" -c '' >/dev/null 2>&1; then
        echo "_env.sh: creating $venv" >&2
        find "$venv" -mindepth 1 -maxdepth 1 ! -name .furniture_env.lock -exec rm -rf {} + || return 1
        hash -r 2>/dev/null || true
        "${FURNITURE_PYTHON:-python3}" -m venv "$venv" || return 1
    else
        echo "_env.sh: refreshing $venv" >&2
    fi
    installer="$(_furniture_env_installer "$venv")"
    _furniture_env_packages "$venv" "$installer" -r "$repo_root/scripts/requirements.txt" || return 1
    _furniture_env_packages "$venv" "$installer" --no-deps -r "$repo_root/scripts/requirements-nodeps.txt" || return 1
    # --use-pep517: a PEP 660 editable install, so pip writes the console
    # scripts to .venv/bin (legacy `setup.py develop` would follow setup.cfg's
    # script_dir, which is meant for colcon). uv always installs editables that way.
    if [ "$installer" = uv ]; then
        _furniture_env_packages "$venv" uv --no-deps --no-build-isolation \
            -e "$repo_root/src/furniture_dsm" -e "$repo_root/src/furniture_sim" || return 1
    else
        _furniture_env_pip "$venv" install -q --no-deps --no-build-isolation --use-pep517 \
            -e "$repo_root/src/furniture_dsm" -e "$repo_root/src/furniture_sim" || return 1
    fi
    # the control-law kernels, then the agent's decision kernels, compiled into their cache once (so
    # that processes started together, ten agent nodes, load them instead of each compiling them), while
    # colcon builds the interface packages (furniture_msgs, the tf2_msgs stand-in) into the venv: the two
    # overlap on two cores
    { "$venv/bin/python" -m furniture_dsm.law && "$venv/bin/python" -m furniture_dsm.agent; } &
    kernels=$!
    "$venv/bin/python" "$repo_root/scripts/build_interfaces.py" "$venv" || rc=1
    wait "$kernels" || rc=1
    [ "$rc" = 0 ] || return 1
    printf '%s\n' "$want" >"$stamp" || return 1
    echo "_env.sh: $venv ready in $(( SECONDS - t0 )) s ($installer)" >&2
}

_furniture_env_main || return 1 2>/dev/null || exit 1
