// The rasteriser of K coupled cases in one set of buffers (issue 9, item 3; layout in
// src/gpu/coupled_batch.rs). Appended by src/gpu/shadergen.rs::batch_cover_source to
// cover.wgsl, whose indexing it rewrites (COVER_BATCH_REWRITES): the entries of all cases lie
// by pass then case, so each pass stays one flat range; `entry_disc` holds the global disc,
// `Entry.disc` the case's own index, `Entry.cell` the case's own cell; each thread finds its
// case through `disc_case` and indexes the per-cell arrays from the case's `cell_base`, its
// covered-cell lists from `list_base`, and 4 list lengths per case. A case whose control row
// does not step is left alone (the one-time passes, `cover.fixed`, serve every case).
// The coupled ensemble's rasteriser (src/gpu/coupled_ensemble.rs).

// CaseCover and CaseControl come from shadergen.rs (CASE_TABLES), shared with the batched
// collide–stream.

@group(0) @binding(12) var<storage, read> case_cover: array<CaseCover>;
@group(0) @binding(13) var<storage, read> disc_case: array<u32>;
@group(0) @binding(14) var<storage, read> control: array<CaseControl>;

// The case of the thread's entry and the first cell of its grid.
var<private> case_id: u32;
var<private> cb: u32;

// The case's own index of global disc k.
fn local_disc(k: u32) -> u32 {
    return k - case_cover[disc_case[k]].disc_base;
}

// The `disc_state` record of global disc k.
fn disc_record(k: u32) -> u32 {
    return case_cover[disc_case[k]].record_base + local_disc(k);
}

// Sets the thread's case from entry e; whether this pass changes that case.
fn enter_case(e: u32, clearing: bool) -> bool {
    case_id = disc_case[entry_disc[e]];
    cb = case_cover[case_id].cell_base;
    let ctl = control[case_id];
    if (clearing) {
        return ctl.step != 0u && ctl.live != 0u;
    }
    return cover.fixed != 0u || ctl.step != 0u;
}

// The moving list of the thread's case.
fn moving_list_base() -> u32 {
    return case_cover[case_id].list_base + case_cover[case_id].moving_list;
}
