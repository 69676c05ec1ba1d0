#!/usr/bin/env bash
# Install WordNet 3.0 for NLTK without network access to NLTK's data server.
#
# Debian's `wordnet-base` and `wordnet-sense-index` packages ship the WordNet 3.0
# database under /usr/share/wordnet. NLTK reads it from <NLTK_DATA>/corpora/wordnet/,
# refuses symbolic and hard links there (so the files are copied), and also opens
# `lexnames`, which Debian leaves out: the repository keeps that file in
# corpus_tools/data/lexnames.
#
# Target: the first entry of $NLTK_DATA if set, else $VIRTUAL_ENV/nltk_data inside a
# virtual environment, else $HOME/nltk_data. Usage: scripts/install_wordnet.sh [--check]
set -euo pipefail

repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
src="${WORDNET_SRC:-/usr/share/wordnet}"

if [[ -n "${NLTK_DATA:-}" ]]; then
  target_root="${NLTK_DATA%%:*}"
elif [[ -n "${VIRTUAL_ENV:-}" ]]; then
  target_root="$VIRTUAL_ENV/nltk_data"
else
  target_root="$HOME/nltk_data"
fi
target="$target_root/corpora/wordnet"

if [[ ! -f "$src/data.noun" || ! -f "$src/index.sense" ]]; then
  if [[ "$src" == /usr/share/wordnet ]] && command -v apt-get >/dev/null 2>&1; then
    echo "install_wordnet: installing Debian packages wordnet-base wordnet-sense-index"
    sudo=""
    [[ "$(id -u)" == 0 ]] || sudo="sudo"
    # --no-install-recommends: the database only, not the WordNet GUI; a fresh machine needs
    # its package lists first.
    $sudo apt-get install -y --no-install-recommends wordnet-base wordnet-sense-index ||
      { $sudo apt-get update && $sudo apt-get install -y --no-install-recommends wordnet-base wordnet-sense-index; }
  fi
fi
if [[ ! -f "$src/data.noun" || ! -f "$src/index.sense" ]]; then
  echo "install_wordnet: no WordNet 3.0 database in $src" >&2
  exit 1
fi

mkdir -p "$target_root/corpora"
staging="$(mktemp -d "$target_root/corpora/.wordnet.XXXXXX")"
trap 'rm -rf "$staging"' EXIT
for pos in noun verb adj adv; do
  cp "$src/data.$pos" "$src/index.$pos" "$src/$pos.exc" "$staging/"
done
cp "$src/index.sense" "$src/cntlist.rev" "$staging/"
cp "$repo_root/corpus_tools/data/lexnames" "$staging/lexnames"
rm -rf "$target"
chmod 755 "$staging"
mv "$staging" "$target"
trap - EXIT
echo "install_wordnet: WordNet 3.0 copied to $target"
