#!/usr/bin/env python3
"""Reference fixtures for localize/src/places/tfidf.rs, computed with scikit-learn.

Generates seeded random training samples (6 places x 40 leaf words, 2-3 samples per
place), sums each place's samples into one document (the paper's documents are places),
and runs

    TfidfVectorizer(smooth_idf=False, norm=None, use_idf=True, sublinear_tf=False,
                    token_pattern=r"\\S+", lowercase=False)

on documents written as word tokens ("w17 w17 w3 ...").  scikit-learn's idf is
ln(|D| / df) + 1 and its tf is the raw count, so the paper's weights are recovered as

    w(i, j) = n(i, j) / sum_k n(k, j) * (idf_sklearn(i) - 1).

The fixture stores the samples, the documents, the converted idf and weights, and for a
few queries the leaf scores (sum of w(i, j) over the words present in the query) and the
DBoW2-style L1 scores (1 - 0.5 * |v_q/|v_q|_1 - v_p/|v_p|_1|_1, query vector from
vectorizer.transform converted the same way).

Words are leaf nodes 1..=40 of a flat tree (root 0). Word 1 is in every sample (idf 0),
word 40 in none.

Usage (from the repository root; needs `pip install scikit-learn`):

    python3 tools/sklearn/tfidf_fixtures.py \
        > localize/src/places/tfidf/testdata/tfidf_fixtures.json
"""

import json
import random
import sys

import numpy as np
import sklearn
from sklearn.feature_extraction.text import TfidfVectorizer

SEED = 20240611
PLACES = 6
WORDS = 40


def random_counts(rng, favourite):
    """One sample: word 1 always, a few place-typical words, a few random others."""
    counts = {1: rng.randint(1, 4)}
    for w in rng.sample(favourite, rng.randint(3, len(favourite))):
        counts[w] = rng.randint(1, 9)
    for w in rng.sample(range(2, WORDS), rng.randint(1, 4)):
        counts[w] = counts.get(w, 0) + rng.randint(1, 2)
    return counts


def as_text(counts):
    return " ".join(f"w{w}" for w, n in sorted(counts.items()) for _ in range(n))


def paper_vector(vectorizer, counts):
    """Paper tf*idf vector (word -> weight) of a bag of words via sklearn."""
    row = vectorizer.transform([as_text(counts)]).toarray()[0]
    total = sum(counts.values())
    out = {}
    for token, col in vectorizer.vocabulary_.items():
        raw = row[col]  # count * (ln(|D|/df) + 1)
        if raw != 0.0:
            idf = vectorizer.idf_[col] - 1.0
            out[int(token[1:])] = raw / (idf + 1.0) / total * idf
    return out


def l1_score(q, p):
    nq, np_ = sum(q.values()), sum(p.values())
    if nq <= 0.0 or np_ <= 0.0:
        return 0.0
    keys = set(q) | set(p)
    return 1.0 - 0.5 * sum(abs(q.get(k, 0.0) / nq - p.get(k, 0.0) / np_) for k in keys)


def main():
    rng = random.Random(SEED)
    places = [f"room-{j}" for j in range(PLACES)]
    samples = []
    for place in places:
        favourite = rng.sample(range(2, WORDS), 6)
        for _ in range(rng.randint(2, 3)):
            samples.append({"place": place, "counts": random_counts(rng, favourite)})
    documents = {p: {} for p in places}
    for s in samples:
        for w, n in s["counts"].items():
            documents[s["place"]][w] = documents[s["place"]].get(w, 0) + n

    vectorizer = TfidfVectorizer(smooth_idf=False, norm=None, use_idf=True,
                                 sublinear_tf=False, token_pattern=r"\S+", lowercase=False)
    vectorizer.fit([as_text(documents[p]) for p in places])
    idf = {int(t[1:]): float(vectorizer.idf_[c] - 1.0) for t, c in vectorizer.vocabulary_.items()}
    weights = {p: paper_vector(vectorizer, documents[p]) for p in places}

    queries = []
    for _ in range(5):
        counts = random_counts(rng, rng.sample(range(2, WORDS), 6))
        counts[WORDS] = 1  # a word no place has: ignored by every score
        queries.append(counts)
    result = []
    for counts in queries:
        qv = paper_vector(vectorizer, counts)
        leaf = {p: float(sum(weights[p].get(w, 0.0) for w in counts)) for p in places}
        l1 = {p: float(l1_score(qv, weights[p])) for p in places}
        result.append({"counts": counts, "leaf_scores": leaf, "l1_scores": l1})

    fixture = {
        "generator": "tools/sklearn/tfidf_fixtures.py",
        "sklearn_version": sklearn.__version__,
        "seed": SEED,
        "words": WORDS,
        "samples": samples,
        "documents": documents,
        "idf": idf,
        "weights": {p: {w: float(v) for w, v in ws.items()} for p, ws in weights.items()},
        "queries": result,
    }
    json.dump(fixture, sys.stdout, indent=1, sort_keys=True)
    sys.stdout.write("\n")


if __name__ == "__main__":
    np.seterr(all="raise")
    main()
