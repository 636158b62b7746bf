//! The links and joints of a URDF document as one tree: every link but the root the child of exactly one
//! joint, with the paths and leaves the chain's base and tip are chosen from.

use std::collections::{BTreeMap, BTreeSet};

use super::UrdfError;
use super::parse::{UJoint, ULink};

pub(super) struct Tree {
    pub(super) links: BTreeMap<String, ULink>,
    pub(super) joints: Vec<UJoint>,
    /// Joint index by child link.
    pub(super) parent_joint: BTreeMap<String, usize>,
    /// Joint indices by parent link, in document order.
    pub(super) children: BTreeMap<String, Vec<usize>>,
    pub(super) root: String,
}

impl Tree {
    pub(super) fn new(links: Vec<ULink>, joints: Vec<UJoint>) -> Result<Tree, UrdfError> {
        let mut by_name = BTreeMap::new();
        let mut order = Vec::new();
        for l in links {
            order.push(l.name.clone());
            if by_name.insert(l.name.clone(), l.clone()).is_some() {
                return Err(UrdfError::DuplicateLink(l.name));
            }
        }
        let mut names = BTreeSet::new();
        let mut parent_joint = BTreeMap::new();
        let mut children: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for (i, j) in joints.iter().enumerate() {
            if !names.insert(j.name.clone()) {
                return Err(UrdfError::DuplicateJoint(j.name.clone()));
            }
            for l in [&j.parent, &j.child] {
                if !by_name.contains_key(l) {
                    return Err(UrdfError::UndefinedLink {
                        joint: j.name.clone(),
                        link: l.clone(),
                    });
                }
            }
            if let Some(&first) = parent_joint.get(&j.child) {
                let first: &UJoint = &joints[first];
                return Err(UrdfError::TwoParents {
                    link: j.child.clone(),
                    first: first.name.clone(),
                    second: j.name.clone(),
                });
            }
            parent_joint.insert(j.child.clone(), i);
            children.entry(j.parent.clone()).or_default().push(i);
        }
        for j in &joints {
            if let Some(m) = &j.mimic {
                if !names.contains(m) {
                    return Err(UrdfError::UndefinedJoint {
                        joint: j.name.clone(),
                        mimicked: m.clone(),
                    });
                }
            }
        }
        let roots: Vec<String> = order
            .iter()
            .filter(|l| !parent_joint.contains_key(*l))
            .cloned()
            .collect();
        let root = match roots.as_slice() {
            [r] => r.clone(),
            [] => {
                return Err(UrdfError::Cycle(order.first().cloned().unwrap_or_default()));
            }
            _ => return Err(UrdfError::TwoRoots(roots)),
        };
        let tree = Tree {
            links: by_name,
            joints,
            parent_joint,
            children,
            root,
        };
        // With one parent per link and one root, a link the root does not reach lies on a cycle.
        let reached = tree.subtree(&tree.root);
        if let Some(l) = order.iter().find(|l| !reached.contains(*l)) {
            return Err(UrdfError::Cycle(l.clone()));
        }
        Ok(tree)
    }

    /// Every link below `from`, `from` included.
    pub(super) fn subtree(&self, from: &str) -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut stack = vec![from.to_string()];
        while let Some(l) = stack.pop() {
            if seen.insert(l.clone()) {
                for &j in self.children.get(&l).into_iter().flatten() {
                    stack.push(self.joints[j].child.clone());
                }
            }
        }
        seen
    }

    /// The joints from `base` down to `tip`, or `None` if `tip` is not below `base`.
    pub(super) fn path(&self, base: &str, tip: &str) -> Option<Vec<usize>> {
        let mut path = Vec::new();
        let mut l = tip.to_string();
        while l != base {
            let &j = self.parent_joint.get(&l)?;
            path.push(j);
            l = self.joints[j].parent.clone();
        }
        path.reverse();
        Some(path)
    }

    /// The leaves below `base` reached through the most movable joints (none if no leaf is reached
    /// through any): the default tip is the end of the longest moving chain, not a camera or flange
    /// fixed to a link part-way.
    pub(super) fn deepest_leaves(&self, base: &str) -> Vec<String> {
        let (mut leaves, mut most) = (Vec::new(), 1);
        let mut stack = vec![(base.to_string(), 0usize)];
        while let Some((l, moved)) = stack.pop() {
            let kids = self.children.get(&l).map(Vec::as_slice).unwrap_or(&[]);
            if kids.is_empty() && moved >= most {
                if moved > most {
                    leaves.clear();
                    most = moved;
                }
                leaves.push(l);
            }
            for &j in kids.iter().rev() {
                let jj = &self.joints[j];
                stack.push((jj.child.clone(), moved + usize::from(jj.kind.movable())));
            }
        }
        leaves
    }
}
