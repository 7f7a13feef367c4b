function y = round(x, digits, type)
% ROUND  Octave's round(x), plus MATLAB's round(x, digits) and round(x, digits, 'significant').
% FTRC.m's progress message calls round(p, 3, 'significant'), which Octave 7's round (one argument)
% refuses; with one argument this is the built-in round, bit for bit.  Nothing but that message uses
% the other forms, and nothing FTRC computes goes through them.
  if nargin == 1
    y = builtin('round', x);
    return
  end
  if nargin == 3 && strcmpi(type, 'significant')
    magnitude = floor(log10(abs(x))) + 1;
    magnitude(x == 0 | ~isfinite(x)) = 0;
    scale = 10 .^ (digits - magnitude);
  else
    scale = 10 .^ digits;
  end
  y = builtin('round', x .* scale) ./ scale;
end
