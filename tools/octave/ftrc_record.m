function ftrc_record(n, k, type, outdir)
% FTRC_RECORD  Run the authors' FTRC(args) (jusevitch/FTRC) and write what it returns as CSV files.
%
%   ftrc_record(n, k, type, outdir) calls FTRC with args.n = n, args.k = k, args.type = type ('kdir' or
%   'kundir') and writes into the existing folder outdir, every double as %.17g (which reads back to
%   the same bits):
%     data.csv         header step,x1,...,xn; the row of step s is data(:, s + 1)', the state at t = s dt
%     misbehaving.csv  header agent; the agents FTRC chose as misbehaving (1-based)
%     normal.csv       header agent; the others
%     adjacency.csv    header j1,...,jn; row i is 1 where agent i hears agent j: FTRC's own
%                      A = diag(diag(L)) - L with L = makegraph(args) (deterministic for kdir and kundir)
%     F.csv            header F; the F that FTRC trimmed with
%
%   Used by scripts/octave_compare.py, which puts this folder on the Octave path before the authors'
%   folder, so that plotFTRC.m, randsample.m and round.m here are the ones FTRC.m calls.
  args.n = n;
  args.k = k;
  args.type = type;
  out = FTRC(args);
  L = makegraph(args);
  A = diag(diag(L)) - L;
  [agents, samples] = size(out.data);
  write_rows(fullfile(outdir, 'data.csv'), ['step' sprintf(',x%d', 1:agents)], ...
             [(0:samples - 1)', out.data']);
  write_rows(fullfile(outdir, 'misbehaving.csv'), 'agent', out.misbehaving(:));
  write_rows(fullfile(outdir, 'normal.csv'), 'agent', out.normal(:));
  write_rows(fullfile(outdir, 'adjacency.csv'), sprintf('j%d,', 1:agents)(1:end - 1), double(A ~= 0));
  write_rows(fullfile(outdir, 'F.csv'), 'F', out.F);
end

function write_rows(path, header, rows)
% WRITE_ROWS  A header line, then one line per row of rows, comma-separated, %.17g.
  fid = fopen(path, 'w');
  if fid < 0
    error('ftrc_record: cannot write %s', path);
  end
  fprintf(fid, '%s\n', header);
  if ~isempty(rows)
    columns = size(rows, 2);
    fprintf(fid, [repmat('%.17g,', 1, columns - 1) '%.17g\n'], rows');
  end
  fclose(fid);
end
