"""`python -m clao_ao_example graph` prints the path of the packaged example graph."""
import sys

from . import GRAPH

if __name__ == "__main__":
    if sys.argv[1:] != ["graph"]:
        sys.exit("usage: python -m clao_ao_example graph")
    print(GRAPH)
