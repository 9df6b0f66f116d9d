# Makes the checkout importable when pytest runs without an installed package (pytest puts the
# directory of this rootdir conftest first on sys.path).
