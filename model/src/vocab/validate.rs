//! Validation of uploaded and imported vocabulary documents; every error names the field.

use super::{
    MAX_BRANCHING, MAX_DEPTH, MAX_DIM, MAX_NODES, MIN_BRANCHING, Metric, Node, VocabError,
    Vocabulary, check_range, invalid,
};

impl Vocabulary {
    /// Checks an uploaded or imported vocabulary: header ranges, node 0 is the root, every
    /// index in range, every non-root node listed exactly once, by its parent, one level below
    /// it, at most `branching` children, centres of the tree's [`Metric`]: `dim` finite components
    /// (`l2`) or `dim / 8` bytes with `dim` a multiple of 8 (`hamming`).
    pub fn validate(&self) -> Result<(), VocabError> {
        if self.id.is_empty() || self.id.len() > 128 {
            return Err(invalid("vocabulary.id", "must be 1..=128 bytes"));
        }
        check_range("vocabulary.dim", self.dim, 1, MAX_DIM)?;
        check_range(
            "vocabulary.branching",
            self.branching,
            MIN_BRANCHING,
            MAX_BRANCHING,
        )?;
        check_range("vocabulary.depth", self.depth, 1, MAX_DEPTH)?;
        if self.metric == Metric::Hamming && !self.dim.is_multiple_of(8) {
            let reason = format!("{} bits is not a whole number of bytes", self.dim);
            return Err(invalid("vocabulary.dim", reason));
        }
        check_range("vocabulary.nodes.len()", self.nodes.len(), 1, MAX_NODES)?;
        let root = &self.nodes[0];
        if root.parent.is_some() || root.level != 0 {
            return Err(invalid(
                "vocabulary.nodes[0]",
                "the root must have parent null and level 0",
            ));
        }
        let mut listed = vec![0u32; self.nodes.len()];
        for (i, node) in self.nodes.iter().enumerate() {
            self.validate_node(i, node, &mut listed)?;
        }
        if let Some(i) = listed.iter().skip(1).position(|&n| n == 0) {
            let reason = "is not listed among its parent's children";
            return Err(invalid(
                format!("vocabulary.nodes[{}].parent", i + 1),
                reason,
            ));
        }
        Ok(())
    }

    fn validate_node(&self, i: usize, node: &Node, listed: &mut [u32]) -> Result<(), VocabError> {
        let field = format!("vocabulary.nodes[{i}]");
        self.validate_centre(&field, node)?;
        if usize::from(node.level) > self.depth {
            return Err(invalid(
                format!("{field}.level"),
                format!("{} exceeds depth {}", node.level, self.depth),
            ));
        }
        if i != 0 && node.parent.is_none_or(|p| p as usize >= self.nodes.len()) {
            return Err(invalid(
                format!("{field}.parent"),
                "must be the index of an existing node",
            ));
        }
        check_range(
            &format!("{field}.children.len()"),
            node.children.len(),
            0,
            self.branching,
        )?;
        for (k, &c) in node.children.iter().enumerate() {
            let cfield = format!("{field}.children[{k}]");
            let Some(child) = self.nodes.get(c as usize).filter(|_| c != 0) else {
                return Err(invalid(cfield, format!("{c} is not a non-root node index")));
            };
            if child.parent != Some(i as u32) {
                return Err(invalid(cfield, format!("node {c} names another parent")));
            }
            if child.level != node.level + 1 {
                return Err(invalid(
                    cfield,
                    format!("node {c} must be at level {}", node.level + 1),
                ));
            }
            listed[c as usize] += 1;
            if listed[c as usize] > 1 {
                return Err(invalid(cfield, format!("node {c} is listed twice")));
            }
        }
        Ok(())
    }

    /// The node's centre matches the metric: `dim` finite components and no bits (`l2`), or
    /// `dim / 8` bytes and no components (`hamming`).
    fn validate_centre(&self, field: &str, node: &Node) -> Result<(), VocabError> {
        let (used, found, expected, other, other_len) = match self.metric {
            Metric::L2 => (
                "centroid",
                node.centroid.len(),
                self.dim,
                "bits",
                node.bits.len(),
            ),
            Metric::Hamming => {
                let bytes = self.dim / 8;
                (
                    "bits",
                    node.bits.len(),
                    bytes,
                    "centroid",
                    node.centroid.len(),
                )
            }
        };
        if found != expected {
            return Err(VocabError::DimMismatch {
                field: format!("{field}.{used}"),
                expected,
                found,
            });
        }
        if other_len != 0 {
            let metric = serde_json::to_string(&self.metric).unwrap_or_default();
            let reason = format!("must be absent in a {metric} vocabulary");
            return Err(invalid(format!("{field}.{other}"), reason));
        }
        if let Some(k) = node.centroid.iter().position(|x| !x.is_finite()) {
            return Err(VocabError::NonFinite {
                field: format!("{field}.centroid[{k}]"),
            });
        }
        Ok(())
    }
}
