"""A network without one of its root variables, for evaluating hidden-variable discovery (#22).

Writes NETWORK with the root ROOT removed: each child's table averaged over ROOT's prior, its
other arcs kept. The result names the variables and states `bel learn --structure --hidden`
learns over; the data come from the full network with ROOT's column dropped, so the
dependence ROOT caused among its children is in the data and not in this graph.

    python benches/peers/hide_root.py data/bayesian-networks/alarm.bif INTUBATION out.bif

Needs pyAgrum (`pip install pyagrum`), used here only to read and write the network. Name OUT
`.bifxml` where pyAgrum's BIF writer rejects the labels (water's `15_MG_L`).
"""

import sys

import pyagrum as gum


def main(src, root, out):
    bn = gum.loadBN(src)
    h = bn.idFromName(root)
    if bn.parents(h):
        sys.exit(f"{root} has parents; only a root can be averaged out by its prior alone")
    prior = bn.cpt(h)
    new = gum.BayesNet(f"{bn.property('name') if bn.properties() else 'network'}_without_{root}")
    kept = [n for n in bn.nodes() if n != h]
    for n in kept:
        new.add(bn.variable(n))
    for n in kept:
        for p in bn.parents(n):
            if p != h:
                new.addArc(bn.variable(p).name(), bn.variable(n).name())
    for n in kept:
        cpt = bn.cpt(n)
        if h in bn.parents(n):
            cpt = (cpt * prior).sumOut([root])
        new.cpt(bn.variable(n).name()).fillWith(cpt)
    gum.saveBN(new, out)
    print(f"{root}'s children:", sorted(bn.variable(c).name() for c in bn.children(h)))


if __name__ == "__main__":
    main(*sys.argv[1:4])
