#!/bin/sh
# Installs the project's git hooks into this clone's hooks folder (called by tools/setup.sh; safe to
# run again). The installed hook is a stub that runs tools/commit-msg of the checkout being committed
# in, so an update of the rule needs no reinstall, and a checkout without it (an old branch) passes.
# A commit-msg hook of your own is left alone.
set -eu
cd "$(dirname "$0")/.."
hooks=$(git rev-parse --git-path hooks 2>/dev/null) || { echo "install_hooks: not a git clone, skipped"; exit 0; }
mkdir -p "$hooks"
target=$hooks/commit-msg
marker="htetro: runs tools/commit-msg"
if [ -e "$target" ] && ! grep -q "$marker" "$target"; then
  echo "install_hooks: $target exists and is not htetro's, left alone" >&2
  exit 0
fi
cat >"$target" <<HOOK
#!/bin/sh
# $marker (installed by tools/install_hooks.sh)
hook="\$(git rev-parse --show-toplevel)/tools/commit-msg"
[ -x "\$hook" ] || exit 0
exec "\$hook" "\$@"
HOOK
chmod +x "$target"
echo "install_hooks: commit-msg (subjects of at most 72 characters)"
